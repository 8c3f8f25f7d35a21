"""What a link to a real arm or master does whatever the middleware: ``ArmLink`` and ``MasterLink``.

A transport's link (``ros1``, ``ros2``) subclasses them and adds only its I/O: how it starts its
node, subscribes, opens its publishers, finds a publisher without a subscriber, and sends a
joint setpoint, a jaw angle, a state command or a force. Everything else is here, once: the
connect handshake (the first samples checked before any publisher exists), the lock with the
latest good sample and the rate window, the gate calls, the watchdog that latches the stale
hold at its deadline, the bounded ``servo_jp``, the status, and a master's pose checks, pedals,
operator watch and force limiter.

The receive side calls ``_measured``, ``_state`` and ``_jaw_measured`` (arm), ``_pose``,
``_gripper``, ``_clutch`` and ``_present`` (master) from the transport's receive thread; they
take the receive time (``time.monotonic``) themselves.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence

from .claims import CLAIMS
from .command import CommandBound
from .force import ForceLimiter
from .gate import STALE_AFTER, STATE_TIMEOUT, ArmGate, ConnectRefused, MeasurementCheck, Sample
from .operator import OperatorWatch

STATE_COMMANDS = ("enable", "disable", "home", "unhome", "pause", "resume")
RATE_WINDOW = 200  # samples over which the measurement rate is given
EVENTS = 1000  # holds and bad samples kept (the newest)


CLUTCH, COAG, OPERATOR = "/footpedals/clutch", "/footpedals/coag", "/console/operator_present"
"""What a dVRK console publishes of its operator: the clutch and COAG pedals, and operator presence (the head
sensor, or its emulation). A remote master reads them."""

class ArmLink:
    """One CRTK arm under ``ns`` whose joints are the scene robot's (names, limits, velocities).

    ``connect`` waits for the first measured_js and operating_state and refuses (ConnectRefused)
    an arm of other joints before it opens a single publisher. Then ``servo_jp(q, period)`` sends
    q bounded, or nothing and says why; ``request_state`` sends an operator's state command.
    ``on_sample``: called from the receive thread with each good ``Sample``, after ``latest`` has it.
    """

    transport = ""  # "ros1", "ros2": the subclass's
    graph = ""  # where the arm's console must run, as a refusal says it: the subclass's

    def __init__(self, ns: str, names: Sequence[str], q_min, q_max, qd_max, jaw: tuple[float, float] | None = None,
                 state_timeout: float | None = STATE_TIMEOUT, stale_after: float = STALE_AFTER,
                 holder: str | None = None, on_sample: Callable[[Sample], None] | None = None):
        self.ns = "/" + ns.strip("/")
        self.holder = holder  # the session that claims the arm at connect (claims.CLAIMS), if any
        self.names = tuple(names)
        self.gate = ArmGate(MeasurementCheck(self.names, qd_max, self.ns + "/measured_js"), state_timeout, stale_after)
        self.bound = CommandBound(self.names, q_min, q_max, qd_max)
        self.jaw_range = jaw
        self.jaw: Sample | None = None
        self.on_sample = on_sample
        self.pub: dict = {}
        self.sent = 0
        self.setpoint: tuple[float, ...] | None = None  # the last servo_jp sent
        self._latest: Sample | None = None
        self._first: Sample | None = None  # checked at connect
        self._stamps: deque[float] = deque(maxlen=RATE_WINDOW)  # header stamps of the last good samples
        self.received = 0  # measured_js messages, good or not
        self._events: deque[tuple[float, str]] = deque(maxlen=EVENTS)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = False
        self._watch: threading.Thread | None = None

    @classmethod
    def for_robot(cls, ns: str, robot, jaw: tuple[float, float] | None = None, **kw):
        """The link of a scene's ``robots.Robot`` (its joint names, limits and velocity limits)."""
        return cls(ns, robot.joint_names, robot.q_min, robot.q_max, robot.qd_max, jaw, **kw)

    # ------------------------------------------------------------------ the transport's part
    def _start(self) -> None:
        """Join the middleware (a node)."""
        raise NotImplementedError

    def _subscribe(self) -> None:
        """measured_js, operating_state, and jaw/measured_js when there is a jaw."""
        raise NotImplementedError

    def _open_publishers(self) -> None:
        """``self.pub``: servo_jp, state_command, and jaw/servo_jp when there is a jaw."""
        raise NotImplementedError

    def _deaf(self) -> list[str]:
        """The topics of ``self.pub`` that no subscriber listens to yet."""
        raise NotImplementedError

    def _send(self, which: str, values) -> None:
        """Send on ``self.pub[which]``: joint positions (servo_jp, jaw/servo_jp) or a command string."""
        raise NotImplementedError

    def _unsubscribe(self) -> None:
        """Close every subscription and publisher."""
        raise NotImplementedError

    # ------------------------------------------------------------------ connecting
    def connect(self, timeout: float = 5.0) -> None:
        """Subscribe, check the first samples, open the publishers; ConnectRefused (and nothing
        sent) for an arm that says nothing, has other joints, or does not listen to commands;
        ArmClaimed (before any middleware call) for an arm another session holds."""
        if self.holder is not None:
            CLAIMS.claim(self.transport, self.ns, self.holder)
        end = time.monotonic() + timeout
        try:
            self._start()
            self._subscribe()
            self._wait(lambda: self._first is not None and self.gate.handshake.received is not None, end)
            if self._first is None or self.gate.handshake.received is None:
                missing = "measured_js" if self._first is None else "operating_state"
                raise ConnectRefused(f"{self.ns}/{missing}: nothing received in {timeout:g} s; expected the arm's "
                                     f"{missing} (is the arm's console running on {self.graph}?)")
            self.gate.check.at_connect(self._first)
            self._open_publishers()
            self._wait(lambda: not self._deaf(), end)
            deaf = self._deaf()
            if deaf:
                raise ConnectRefused(f"{', '.join(deaf)}: no subscriber in {timeout:g} s; expected the arm to "
                                     "listen there")
        except Exception:  # refused, or the middleware not there: nothing stays open, the claim is released
            self.close()
            raise
        self._watch = threading.Thread(target=self._watchdog, name=f"remote-arm{self.ns}", daemon=True)
        self._watch.start()

    @staticmethod
    def _wait(done, end: float) -> None:
        while not done() and time.monotonic() < end:
            time.sleep(0.005)  # and what is published before a subscriber connected is lost

    # ------------------------------------------------------------------ the receive thread
    def _measured(self, position: Sequence[float], names: Sequence[str], stamp: float) -> None:
        """A measured_js: checked by the gate; a good one becomes the latest."""
        now = time.monotonic()
        s = Sample(tuple(position), tuple(names), stamp, now)
        if self._first is None:
            self._first = s
        why = self.gate.measured(s)
        with self._wake:
            self.received += 1
            if why is None:
                self._latest = s
                self._stamps.append(s.stamp)
            elif why != "old":
                self._events.append((now, why))
            self._wake.notify()
        if why is None and self.on_sample is not None:
            self.on_sample(s)

    def _state(self, state: str, homed: bool) -> None:
        now = time.monotonic()
        was = self.gate.held
        self.gate.state(state, homed, now)
        with self._wake:
            if was is None and self.gate.held is not None:
                self._events.append((now, self.gate.held))
            self._wake.notify()

    def _jaw_measured(self, position: Sequence[float], names: Sequence[str], stamp: float) -> None:
        s = Sample(tuple(position), tuple(names), stamp, time.monotonic())
        if len(s.position) == 1 and math.isfinite(s.position[0]):
            with self._lock:
                self.jaw = s

    def _watchdog(self) -> None:
        """Latch the hold at the stale (or state-timeout) deadline, and note when it did."""
        with self._wake:
            while not self._stop:
                deadlines = [d for d in (self.gate.freshness.deadline(), self._state_deadline()) if d is not None]
                wait = min(deadlines, default=time.monotonic() + 0.1) - time.monotonic()
                if wait > 0:
                    self._wake.wait(min(wait, 0.1) + 1e-4)
                    continue
                was = self.gate.held
                now = time.monotonic()
                why = self.gate.permits(now)
                if why is not None and was is None:
                    self._events.append((now, why))
                self._wake.wait(0.1)  # held: nothing more to watch until a new sample or state

    def _state_deadline(self) -> float | None:
        h = self.gate.handshake
        return None if h.received is None or h.timeout is None else h.received + h.timeout

    # ------------------------------------------------------------------ the session's side
    def latest(self) -> Sample | None:
        """The last good measured_js (position, names, header stamp, receive time)."""
        with self._lock:
            return self._latest

    def events(self) -> list[tuple[float, str]]:
        """(monotonic time, what happened) of every hold and bad sample so far."""
        with self._lock:
            return list(self._events)

    def status(self) -> dict:
        """What the console shows: state, homed, the measurement rate (Hz: 1 / the median interval of
        the last RATE_WINDOW samples' stamps, the arm's rate), the age of the last (s), why it holds."""
        now = time.monotonic()
        with self._lock:
            t, last = list(self._stamps), self._latest
        gaps = sorted(b - a for a, b in zip(t, t[1:]))
        h = self.gate.handshake
        return {"namespace": self.ns, "transport": self.transport, "operating_state": h.state, "homed": h.homed,
                "rate_hz": 1.0 / gaps[len(gaps) // 2] if gaps and gaps[len(gaps) // 2] > 0 else 0.0,
                "age_s": None if last is None else now - last.received, "holding": self.gate.permits(now),
                "sent": self.sent}

    def servo_jp(self, q: Sequence[float], period: float) -> str | None:
        """Send q as the joint setpoint, bounded (``command``); None if sent, else why not."""
        why = self.gate.permits(time.monotonic()) if self.pub else f"{self.ns}: not connected"
        last = self.latest()
        if why is None and last is None:
            why = "no good measured_js yet"
        if why is not None:
            return why
        out = self.bound.bound(q, last.position, period)
        if out.setpoint is None:
            return out.why
        self._send("servo_jp", out.setpoint)
        self.setpoint = out.setpoint
        self.sent += 1
        return None

    def jaw_servo_jp(self, angle: float) -> str | None:
        """The jaw's setpoint (rad), clamped to its range; sent only when the arm may be commanded."""
        why = self.gate.permits(time.monotonic()) if self.pub else f"{self.ns}: not connected"
        if why is None and (self.jaw_range is None or not math.isfinite(angle)):
            why = "jaw/servo_jp: no jaw" if self.jaw_range is None else f"jaw/servo_jp: {angle!r} is not finite"
        if why is not None:
            return why
        lo, hi = self.jaw_range
        self._send("jaw/servo_jp", (min(max(float(angle), lo), hi),))
        return None

    def request_state(self, command: str) -> None:
        """An operator's state command (enable, home, ...): the only way vfi-teleop sends one."""
        if command not in STATE_COMMANDS:
            raise ValueError(f"state_command {command!r}: unknown; allowed: {', '.join(STATE_COMMANDS)}")
        if not self.pub:
            raise ConnectRefused(f"{self.ns}/state_command: not connected; allowed: after connect()")
        self._send("state_command", command)

    def reengage(self) -> str | None:
        """The operator clutched in: commands resume if every check passes (None), else why not."""
        return self.gate.reengage(time.monotonic())

    def close(self) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        self._unsubscribe()
        self.pub = {}
        if self._watch is not None:
            self._watch.join(1.0)
        if self.holder is not None:
            CLAIMS.release(self.transport, self.ns, self.holder)


class MasterLink:
    """One CRTK master (an MTM, a Touch, a Force Dimension device) under ``ns``: its pose, gripper,
    pedals and operator, and its force limited (``force.ForceLimiter``)."""

    def __init__(self, ns: str, device: str = "mtm", bound: float | None = None, rate: float | None = None,
                 on_sample: Callable[[tuple], None] | None = None):
        self.ns = "/" + ns.strip("/")
        self.on_sample = on_sample  # called from the receive thread with each good measured_cp (``pose``)
        self.force = ForceLimiter(device, bound, rate)
        self.watch = OperatorWatch()
        self.pose: tuple | None = None  # (position m, wxyz, header stamp s, receive time s)
        self.gripper: float | None = None
        self.clutch = False
        self._lock = threading.Lock()
        self.pub: dict = {}

    def _send_force(self, force: tuple[float, float, float]) -> None:
        """Send the force (N) on body/servo_cf: the transport's."""
        raise NotImplementedError

    def _pose(self, position: Sequence[float], wxyz: Sequence[float], stamp: float) -> None:
        values = (*position, *wxyz)
        if not all(math.isfinite(v) for v in values) or abs(math.fsum(v * v for v in values[3:]) - 1.0) > 1e-3:
            return  # not a pose: not a device sample either (the stream counts as stopped)
        now = time.monotonic()
        with self._lock:
            self.pose = pose = (tuple(position), tuple(wxyz), stamp, now)
        self.watch.device_sample(now)
        if self.on_sample is not None:
            self.on_sample(pose)

    def _gripper(self, position: Sequence[float]) -> None:
        if len(position) >= 1 and math.isfinite(position[0]):
            self.gripper = float(position[0])

    def _clutch(self, buttons: Sequence[int]) -> None:
        if len(buttons) >= 1 and buttons[0] in (0, 1):
            self.clutch = buttons[0] == 1

    def _present(self, buttons: Sequence[int]) -> None:
        if len(buttons) >= 1 and buttons[0] in (0, 1):
            self.watch.operator_present(buttons[0] == 1)

    def driving(self) -> str | None:
        """None while the master drives its robot; else why it stops, as a clutch."""
        return "clutch pressed" if self.clutch else self.watch.driving(time.monotonic())

    def send_force(self, force: Sequence[float], dt: float) -> tuple[tuple[float, float, float], bool]:
        """Eq. (7)'s force (N, the master's base frame) limited, on body/servo_cf; (sent, saturated)."""
        out, saturated = self.force.step(force, dt, engaged=self.driving() is None)
        sent = (float(out[0]), float(out[1]), float(out[2]))
        self._send_force(sent)
        return sent, saturated
