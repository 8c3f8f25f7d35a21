"""A session's remote arms and masters over CRTK: measurements in as commands, setpoints and forces out.

``RemoteLink`` (the ``status.RemoteLinks`` of a live session) puts real arms and masters behind a
session's QP. For each remote arm (``--arm psm_left=PSM1``: a robot of the scene under a CRTK namespace):

    measured_js (rospy's thread, ``on_sample``)  ->  ``measured.SetMeasuredJoints`` streamed to the loop
    the next period solves Problem (6) at the measured q; its row's q  ->  servo_jp (``CommandBound``)
    the row's jaw  ->  jaw/servo_jp

and for each remote master (``--master left=MTML[:device]``: a master of the scene):

    measured_cp (+ gripper)  ->  the master's pose (``commands.device_sample``) streamed to the loop
    the row's eq. (7) force  ->  body/servo_cf (``ForceLimiter``: saturated, rate-limited)

The sender thread waits on the period ring's commit signal and sends the first row computed from a
new measurement at once: the measurement-to-command path waits on nothing slower than the next
period. Between measurements it sends the newest row's setpoints and forces at ``send_rate`` (rospy
publishes from Python, tens of microseconds a message: three topics at 1 kHz are CPU a lab's PC may
not spare). The bound of a servo_jp is the joint limits and ``qd_max (age + dt)`` around the last
measurement, ``age`` the measurement's age: between two measurements (a 100 Hz arm, a 1 kHz loop)
the loop integrates from its own setpoint, which moves at most ``qd_max`` a second.

The supervisor thread (every ``SUPERVISE`` s) keeps each remote master's clutch in the session: the
master is clutched (``operator.clutch_command``: the tool holds, its force ramps to zero) while its
pedal is pressed, the operator is away (``RemoteMaster.driving``) or the arm it drives holds (the
gate: a state, a stale or bad measurement). An arm that held resumes only when the operator clutches
in again: the master's clutch pedal pressed and released re-engages it (``RemoteArm.reengage``). The
operator's presence is the session's ``operator_present``, as for the CRTK bridge.
"""

from __future__ import annotations

import importlib
import os
import select
import threading
import time
from collections import deque

import numpy as np

from ...runtime.interface import LoopUnavailable
from ...sim import commands
from ...sim.errors import InputError
from ...sim.measured import measured_joints
from .gate import STALE_AFTER, STATE_TIMEOUT
from .operator import clutch_command
from .spec import ArmSpec, MachineClaim, MasterSpec
from .status import OPERATOR_REQUESTS, LinkStatus

SUPERVISE = 0.002  # s: the supervisor's period (clutch, presence, re-engage)
WAKE = 0.001  # s: the sender's longest sleep when a commit signal was taken by another reader
SEND_RATE = 250.0  # Hz: setpoints and forces between measurements (a row from a new measurement goes at once)
LATENCIES = 20000  # measurement-to-command latencies kept (the newest)


class _Arm:
    """One remote arm's place in the link: its robot, its row slices, its master, its state."""

    def __init__(self, spec: ArmSpec, link, robot_index: int):
        self.spec, self.name, self.i = spec, spec.robot, robot_index
        layout, scene = link.loop.period_layout, link.loop.scene
        self.q = layout.robot(spec.robot).q
        self.master = next((m.name for m in scene.masters if m.robot == spec.robot), None)
        self.jaw = None if self.master is None or link.loop.rig.jaw_range(robot_index) is None \
            else layout.master(self.master).jaw
        self.held: str | None = "not engaged yet: clutch in"
        self.pending: tuple[int, float, float] | None = None  # (journal count, receive time, stamp)
        self.link = None  # the transport's RemoteArm


class _Master:
    def __init__(self, spec: MasterSpec, link):
        self.spec, self.name = spec, spec.master
        self.force = link.loop.period_layout.master(spec.master).force
        self.robot = next(m.robot for m in link.loop.scene.masters if m.name == spec.master)
        self.clutched: bool | None = None  # as the session was last told
        self.holding: str | None = None
        self.pedal = False  # the clutch pedal as last seen (a press and release re-engages)
        self.saturated = False
        self.last_send = time.monotonic()
        self.stamps: deque[float] = deque(maxlen=200)
        self.link = None  # the transport's RemoteMaster


class RemoteLink:
    """The remote arms and masters of one session's ``loop`` (see the module docstring)."""

    def __init__(self, loop, transport: str, arms: list[ArmSpec], masters: list[MasterSpec],
                 stale_after: float = STALE_AFTER, holder: str = "default", claims: list[MachineClaim] | None = None,
                 module=None, say=lambda line: None, state_timeout: float | None = STATE_TIMEOUT,
                 send_rate: float = SEND_RATE, options: dict | None = None):
        self.loop, self.transport, self.holder, self.say = loop, transport, holder, say
        self._module = module  # the transport's RemoteArm and RemoteMaster (None: app.bridge.remote.<transport>)
        self._options = dict(options or {})  # the transport's own (ros2: endpoint, domain)
        self.dt = loop.scene.controller.dt
        self.arms = [_Arm(a, self, loop.scene.robot_index(a.robot)) for a in arms]
        self.masters = [_Master(m, self) for m in masters]
        self.stale_after, self.state_timeout = stale_after, state_timeout
        self._send_period, self._last_send = 1.0 / send_rate, 0.0
        self.latency: deque[float] = deque(maxlen=LATENCIES)  # s: measured_js received -> its servo_jp sent
        self.latency_stamp: deque[float] = deque(maxlen=LATENCIES)  # s: measured_js stamp -> servo_jp sent
        self.errors: deque[tuple[float, str]] = deque(maxlen=100)
        self._present: bool | None = None
        self._head = loop.period_layout.head
        self._claims: list[MachineClaim] = list(claims or [])  # taken already (``take_claims``), else at connect
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # ------------------------------------------------------------------ connecting
    def connect(self, timeout: float = 10.0) -> RemoteLink:
        """Claim every arm (this machine's claims and the process's), connect the arms and masters,
        and start the threads; ArmClaimed or ConnectRefused (everything closed) otherwise."""
        mod = self._module or importlib.import_module(f"{__package__}.{self.transport}")
        try:
            if not self._claims:
                self._claims = take_claims(self.transport, [a.spec for a in self.arms], self.holder)
            for a in self.arms:
                r, jaw = self.loop.rig.robots[a.i], None if a.jaw is None else self.loop.rig.jaw_range(a.i)
                a.link = mod.RemoteArm.for_robot(a.spec.namespace, r, jaw, state_timeout=self.state_timeout,
                                                 stale_after=self.stale_after, holder=self.holder,
                                                 on_sample=lambda s, a=a: self._measured(a, s), **self._options)
                a.link.connect(timeout)
            for m in self.masters:
                m.link = mod.RemoteMaster(m.spec.namespace, m.spec.device, on_sample=lambda p, m=m: self._pose(m, p),
                                          **self._options)
                m.link.connect()
        except Exception:  # refused, claimed, or ROS missing: nothing stays open
            self.close()
            raise
        for target, name in ((self._send_loop, "remote-send"), (self._supervise_loop, "remote-supervise")):
            t = threading.Thread(target=target, name=f"{name}-{self.holder}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        for x in [a.link for a in self.arms] + [m.link for m in self.masters]:
            if x is not None:
                x.close()
        for c in self._claims:
            c.release()
        self._claims, self._threads = [], []

    # ------------------------------------------------------------------ in (rospy's threads)
    def _measured(self, a: _Arm, sample) -> None:
        """A good measured_js: the session's q (and jaw) before the next period."""
        jaw = a.link.jaw
        try:
            self.loop.stream(measured_joints(self.loop.rig, a.name, sample.position,
                                             None if jaw is None or a.jaw is None else jaw.position[0], sample.stamp))
        except (InputError, LoopUnavailable) as exc:
            self._error(f"{a.spec.namespace}/measured_js: {exc}")
            return
        journal = getattr(self.loop, "journal", None)
        if journal is not None:
            a.pending = (journal.count, sample.received, sample.stamp)

    def _pose(self, m: _Master, pose) -> None:
        """A good measured_cp: the master's pose and its gripper as the jaw, before the next period."""
        position, wxyz, stamp, received = pose
        m.stamps.append(stamp)
        grip = m.link.gripper
        rng = self.loop.rig.jaw_range(self.loop.scene.robot_index(m.robot))
        jaw = None if grip is None or rng is None else min(max(grip, rng[0]), rng[1])
        try:
            self.loop.stream(commands.device_sample(self.loop.rig, m.name, position, wxyz, stamp, jaw))
        except (InputError, LoopUnavailable) as exc:
            self._error(f"{m.spec.namespace}/measured_cp: {exc}")

    # ------------------------------------------------------------------ out: the sender thread
    def _send_loop(self) -> None:
        ring = self.loop.period_ring
        fd = os.dup(ring.signal_fd)
        ring.wait()
        reader = ring.reader()
        try:
            while not self._stop.is_set():
                select.select([fd], [], [], WAKE)
                if not _drain(fd):  # the loop's pipe closed (the session stops): no more signals
                    time.sleep(WAKE)
                rows = reader.take()
                if len(rows):
                    self._send(rows[-1])
        finally:
            reader.close()
            ring.unwait()
            os.close(fd)

    def _send(self, row: np.ndarray) -> None:
        """Each arm's setpoint and jaw, each master's force, from the newest row: at once when the row
        is the first computed from a new measurement, else at most ``send_rate`` times a second."""
        commands_before = row[self._head.commands][0]
        now = time.monotonic()
        fresh = any(a.pending is not None and a.pending[0] <= commands_before for a in self.arms)
        if not fresh and now - self._last_send < self._send_period:
            return
        self._last_send = now
        for a in self.arms:
            self._send_arm(a, row, commands_before)
        for m in self.masters:
            _, m.saturated = m.link.send_force(row[m.force], min(max(now - m.last_send, self.dt), 0.05))
            m.last_send = now

    def _send_arm(self, a: _Arm, row: np.ndarray, commands_before: float) -> None:
        last = a.link.latest()
        age = 0.0 if last is None else max(0.0, time.monotonic() - last.received)
        why = a.link.servo_jp(row[a.q], self.dt + age)
        if why != a.held:
            self.say(f"arm {a.name} ({a.spec.namespace}): " + ("commands resume" if why is None else f"holds: {why}"))
        a.held = why
        if why is not None:
            return
        if a.jaw is not None and np.isfinite(row[a.jaw][0]):
            a.link.jaw_servo_jp(float(row[a.jaw][0]))
        p = a.pending
        if p is not None and p[0] <= commands_before:
            a.pending = None
            self.latency.append(time.monotonic() - p[1])
            self.latency_stamp.append(time.time() - p[2])

    # ------------------------------------------------------------------ the supervisor thread
    def _supervise_loop(self) -> None:
        while not self._stop.wait(SUPERVISE):
            try:
                self._presence()
                for m in self.masters:
                    self._supervise_master(m)
            except Exception as exc:  # noqa: BLE001 - say it and go on: a dead supervisor would never re-engage
                self.say(f"the link's supervisor: {type(exc).__name__}: {exc}")

    def _presence(self) -> None:
        if not self.masters:
            return
        present = self.masters[0].link.watch.present
        if present != self._present:
            self._apply(commands.operator_present(present), self.masters[0])
            self._present = present

    def _supervise_master(self, m: _Master) -> None:
        """Clutch the master while it must not drive; a clutch-in (pedal released) re-engages its arm."""
        arm = next((a for a in self.arms if a.name == m.robot), None)
        pedal = m.link.clutch
        if m.pedal and not pedal and arm is not None and arm.held is not None:
            arm.held = arm.link.reengage()
            self.say(f"clutch-in on {m.spec.namespace}: arm {arm.name} " +
                     ("re-engaged" if arm.held is None else f"still holds: {arm.held}"))
        m.pedal = pedal
        m.holding = m.link.driving() or (None if arm is None or arm.held is None else f"{arm.name}: {arm.held}")
        want = m.holding is not None
        if want != m.clutched:
            c = clutch_command(self.loop.scene, m.name) if want else commands.clutch(self.loop.scene, m.name, False)
            if self._apply(c, m):
                m.clutched = want

    def _apply(self, command, m: _Master) -> bool:
        try:
            self.loop.apply(command)
            return True
        except (InputError, LoopUnavailable) as exc:
            self._error(f"{m.spec.namespace}: {command.op}: {exc}")
            return False

    def _error(self, text: str) -> None:
        """Keep an input the session refused; say it when it differs from the last one (no 200 lines a second)."""
        if not self.errors or self.errors[-1][1] != text:
            self.say(text)
        self.errors.append((time.monotonic(), text))

    # ------------------------------------------------------------------ RemoteLinks
    def statuses(self) -> list[LinkStatus]:
        out = []
        for a in self.arms:
            st = a.link.status()
            out.append(LinkStatus(a.name, "arm", self.transport, st["namespace"], st["operating_state"], st["homed"],
                                  st["rate_hz"], st["age_s"], st["holding"] or a.held, a.link.setpoint))
        now = time.monotonic()
        for m in self.masters:
            pose = m.link.pose
            out.append(LinkStatus(m.name, "master", self.transport, m.link.ns, None, None, _rate(m.stamps),
                                  None if pose is None else now - pose[3], m.holding, None, m.saturated))
        return out

    def request_state(self, name: str, command: str) -> None:
        arms = {a.name: a for a in self.arms}
        if name not in arms:
            raise ValueError(f"arm {name!r}: not a remote arm of this session; allowed: {', '.join(arms) or '(none)'}")
        if command not in OPERATOR_REQUESTS:
            raise ValueError(f"state_command {command!r}: not an operator's request; allowed: "
                             f"{', '.join(OPERATOR_REQUESTS)}")
        arms[name].link.request_state(command)

    def latency_figures(self) -> dict[str, float | int]:
        """Median and p99 (s) of measured_js received -> servo_jp sent, and of its stamp -> sent."""
        out: dict[str, float | int] = {"samples": len(self.latency)}
        for key, values in (("path", list(self.latency)), ("stamp", list(self.latency_stamp))):
            if values:
                out[f"{key}_median"], out[f"{key}_p99"] = (float(x) for x in np.quantile(values, [0.5, 0.99]))
        return out


def take_claims(transport: str, arms: list[ArmSpec], holder: str) -> list[MachineClaim]:
    """Hold every arm for ``holder`` on this machine (ArmClaimed naming the holder; none kept then)."""
    held: list[MachineClaim] = []
    try:
        for a in arms:
            held.append(MachineClaim(transport, a.namespace, holder).take())
    except Exception:
        for c in held:
            c.release()
        raise
    return held


def _drain(fd: int) -> bool:
    """Read every signal byte there is; False when the pipe is closed."""
    try:
        while os.read(fd, 65536):
            pass
    except (BlockingIOError, InterruptedError):
        return True
    except OSError:
        return False
    return False


def _rate(stamps: deque[float]) -> float:
    """1 / the median interval of the stamps (Hz; 0 with fewer than two)."""
    t = list(stamps)
    gaps = sorted(b - a for a, b in zip(t, t[1:]))
    return 1.0 / gaps[len(gaps) // 2] if gaps and gaps[len(gaps) // 2] > 0 else 0.0
