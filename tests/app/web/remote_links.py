"""A ``RemoteLinks`` for tests, over the real safety pieces: ``ArmGate`` per arm, ``OperatorWatch`` and
``ForceLimiter`` per master, fed with samples by the test. Every status field is read from those
objects' state (what the real link does), never written by hand; ``request_state`` records each
request (and sends nothing: there is no arm).
"""

from __future__ import annotations

import statistics
import threading
import time

from app.bridge.remote.force import ForceLimiter
from app.bridge.remote.gate import STALE_AFTER, ArmGate, MeasurementCheck, Sample
from app.bridge.remote.operator import OperatorWatch
from app.bridge.remote.status import OPERATOR_REQUESTS, LinkStatus


class _Link:
    def __init__(self, name: str, namespace: str, transport: str):
        self.name, self.namespace, self.transport = name, namespace, transport
        self.stamps: list[float] = []
        self.received: float | None = None

    def rate(self) -> float:
        """1 / the median stamp interval (Hz), 0 before two samples (what the link reports)."""
        gaps = [b - a for a, b in zip(self.stamps, self.stamps[1:]) if b > a]
        return 1.0 / statistics.median(gaps) if gaps else 0.0

    def age(self, now: float) -> float | None:
        return None if self.received is None else now - self.received


class GateLinks:
    """Arms ``{name: (namespace, joint names, qd_max)}`` and masters ``{name: namespace}`` on ``transport``;
    ``stale_after``: the arms' gates' bound (s)."""

    def __init__(self, arms: dict, masters: dict | None = None, transport: str = "ros1", clock=time.monotonic,
                 stale_after: float = STALE_AFTER):
        self.clock, self.transport = clock, transport
        self.arms = {n: _Link(n, ns, transport) for n, (ns, _, _) in arms.items()}
        self.gates = {n: ArmGate(MeasurementCheck(names, qd, f"{ns}/measured_js"), state_timeout=None,
                                  stale_after=stale_after)
                      for n, (ns, names, qd) in arms.items()}
        self.joint_names = {n: tuple(names) for n, (_, names, _) in arms.items()}
        self.setpoints: dict[str, tuple[float, ...] | None] = {n: None for n in arms}
        self.masters = {n: _Link(n, ns, transport) for n, ns in (masters or {}).items()}
        self.watches = {n: OperatorWatch() for n in self.masters}
        self.forces = {n: ForceLimiter("mtm") for n in self.masters}
        self.saturated = {n: False for n in self.masters}
        self.requests: list[tuple[str, str]] = []
        self._lock = threading.Lock()

    # ---- fed by the test (the link's subscriber threads in real life)
    def state(self, arm: str, state: str, homed: bool) -> None:
        self.gates[arm].state(state, homed, self.clock())

    def measure(self, arm: str, q, stamp: float) -> str | None:
        link, now = self.arms[arm], self.clock()
        why = self.gates[arm].measured(Sample(tuple(float(x) for x in q), self.joint_names[arm], stamp, now))
        if why is None:
            link.stamps, link.received = (link.stamps + [stamp])[-50:], now
        return why

    def engage(self, arm: str) -> str | None:
        """The operator clutched in: the latch clears if every check passes."""
        return self.gates[arm].reengage(self.clock())

    def send(self, arm: str, setpoint) -> bool:
        """A servo_jp the session computed: kept as the setpoint only if the gate permits it now."""
        if self.gates[arm].permits(self.clock()) is not None:
            return False
        self.setpoints[arm] = tuple(float(x) for x in setpoint)
        return True

    def master_sample(self, master: str, stamp: float, present: bool = True) -> None:
        link, now = self.masters[master], self.clock()
        self.watches[master].operator_present(present)
        self.watches[master].device_sample(now)
        link.stamps, link.received = (link.stamps + [stamp])[-50:], now

    def force(self, master: str, wrench, dt: float = 0.001) -> None:
        _, self.saturated[master] = self.forces[master].step(wrench, dt)

    # ---- the RemoteLinks protocol
    def statuses(self) -> list[LinkStatus]:
        now = self.clock()
        out = []
        for n, link in self.arms.items():
            g = self.gates[n]
            hs = g.handshake
            out.append(LinkStatus(n, "arm", link.transport, link.namespace, hs.state,
                                  None if hs.state is None else hs.homed, link.rate(), link.age(now), g.permits(now),
                                  self.setpoints[n]))
        for n, link in self.masters.items():
            out.append(LinkStatus(n, "master", link.transport, link.namespace, None, None, link.rate(), link.age(now),
                                  self.watches[n].driving(now), force_saturated=bool(self.saturated[n])))
        return out

    def request_state(self, name: str, command: str) -> None:
        if name not in self.arms:
            raise ValueError(f"no remote arm {name!r}; remote arms: {', '.join(self.arms)}")
        if command not in OPERATOR_REQUESTS:
            raise ValueError(f"command {command!r}; allowed: {', '.join(OPERATOR_REQUESTS)}")
        with self._lock:
            self.requests.append((name, command))


def dvrk_links(rig, arms: dict[str, str], masters: dict[str, str] | None = None, **kw) -> GateLinks:
    """``GateLinks`` for the robots of ``rig`` named in ``arms`` ({robot: namespace}), with their joints."""
    spec = {}
    for name, ns in arms.items():
        r = rig.robots[[x.name for x in rig.robots].index(name)]
        spec[name] = (ns, r.joint_names, r.qd_max)
    return GateLinks(spec, masters, **kw)
