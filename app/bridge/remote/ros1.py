"""The CRTK link to a real arm and a real master on ROS 1 (Debian's rospy, see ``bridge.debian``).

``RemoteArm`` subscribes ``<ns>/measured_js``, ``<ns>/operating_state`` and ``<ns>/jaw/measured_js``
and publishes ``<ns>/servo_jp``, ``<ns>/jaw/servo_jp`` and ``<ns>/state_command``, every command
through the safety layer (``gate.ArmGate``, ``command.CommandBound``). ``RemoteMaster`` subscribes
``<ns>/measured_cp``, ``<ns>/gripper/measured_js``, the foot pedals and ``console/operator_present``
and publishes the force (``force.ForceLimiter``) on ``<ns>/body/servo_cf``, after a latched
``<ns>/body/set_cf_orientation_absolute`` true: the dVRK then reads the force in the MTM's base
orientation, applied at the handle (README "Real arms behind the QP").

I/O stays off the control thread: rospy's threads run the callbacks, which keep the latest sample
with its header stamp and receive time (``time.monotonic``) under a lock; publishers are queued
(``publish`` serializes the message, tens of microseconds, and hands it to rospy's sending
thread). A watchdog thread of each arm wakes at
the stale deadline of the last measurement and latches the hold then, with the time it did
(``events``), whether or not anything asks.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence

from ..debian import import_rospy
from .claims import CLAIMS
from .command import CommandBound
from .force import ForceLimiter
from .gate import STALE_AFTER, STATE_TIMEOUT, ArmGate, ConnectRefused, MeasurementCheck, Sample
from .operator import OperatorWatch

QUEUE = 10
STATE_COMMANDS = ("enable", "disable", "home", "unhome", "pause", "resume")
RATE_WINDOW = 200  # samples over which the measurement rate is given
EVENTS = 1000  # holds and bad samples kept (the newest)
CLUTCH, COAG, OPERATOR = "/footpedals/clutch", "/footpedals/coag", "/console/operator_present"


def ros1_node(name: str = "vfi_teleop_remote"):
    """rospy, its node started once in this process (a process has one ROS 1 node)."""
    rospy = import_rospy()
    if not rospy.core.is_initialized():
        rospy.init_node(name, anonymous=False, disable_signals=True, disable_rosout=True)
    return rospy


def _stamp(rospy, msg):
    msg.header.stamp = rospy.Time.now()
    return msg


class RemoteArm:
    """One CRTK arm under ``ns`` whose joints are the scene robot's (names, limits, velocities).

    ``connect`` waits for the first measured_js and operating_state and refuses (ConnectRefused)
    an arm of other joints before it opens a single publisher. Then ``servo_jp(q, period)`` sends
    q bounded, or nothing and says why; ``request_state`` sends an operator's state command.
    """

    def __init__(self, ns: str, names: Sequence[str], q_min, q_max, qd_max, jaw: tuple[float, float] | None = None,
                 state_timeout: float | None = STATE_TIMEOUT, stale_after: float = STALE_AFTER,
                 holder: str | None = None, on_sample: Callable[[Sample], None] | None = None):
        self.ns = "/" + ns.strip("/")
        self.on_sample = on_sample  # called from rospy's thread with each good measured_js (a session's link)
        self.setpoint: tuple[float, ...] | None = None  # the last servo_jp sent
        self.holder = holder  # the session that claims the arm at connect (claims.CLAIMS), if any
        self.names = tuple(names)
        self.gate = ArmGate(MeasurementCheck(self.names, qd_max, self.ns + "/measured_js"), state_timeout, stale_after)
        self.bound = CommandBound(self.names, q_min, q_max, qd_max)
        self.jaw_range = jaw
        self.jaw: Sample | None = None
        self.pub: dict = {}
        self.sent = 0
        self._latest: Sample | None = None
        self._first: Sample | None = None  # checked at connect
        self._stamps: deque[float] = deque(maxlen=RATE_WINDOW)  # header stamps of the last good samples
        self.received = 0  # measured_js messages, good or not
        self._events: deque[tuple[float, str]] = deque(maxlen=EVENTS)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = False
        self._subs: list = []
        self._watch: threading.Thread | None = None

    @classmethod
    def for_robot(cls, ns: str, robot, jaw: tuple[float, float] | None = None, **kw) -> RemoteArm:
        """The link of a scene's ``robots.Robot`` (its joint names, limits and velocity limits)."""
        return cls(ns, robot.joint_names, robot.q_min, robot.q_max, robot.qd_max, jaw, **kw)

    # ------------------------------------------------------------------ connecting
    def connect(self, timeout: float = 5.0) -> None:
        """Subscribe, check the first samples, open the publishers; ConnectRefused (and nothing
        sent) for an arm that says nothing, has other joints, or does not listen to commands;
        ArmClaimed (before any ROS call) for an arm another session holds."""
        if self.holder is not None:
            CLAIMS.claim("ros1", self.ns, self.holder)
        self.rospy = ros1_node()
        end = time.monotonic() + timeout
        try:
            self._subscribe()
            self._wait(lambda: self._first is not None and self.gate.handshake.received is not None, end)
            if self._first is None or self.gate.handshake.received is None:
                missing = "measured_js" if self._first is None else "operating_state"
                raise ConnectRefused(f"{self.ns}/{missing}: nothing received in {timeout:g} s; expected the arm's "
                                     f"{missing} (is the arm's console running on this ROS master?)")
            self.gate.check.at_connect(self._first)
            self._open_publishers()
            self._wait(lambda: all(p.get_num_connections() for p in self.pub.values()), end)
            deaf = [p.name for p in self.pub.values() if not p.get_num_connections()]
            if deaf:
                raise ConnectRefused(f"{', '.join(deaf)}: no subscriber in {timeout:g} s; expected the arm to "
                                     "listen there")
        except ConnectRefused:
            self.close()
            raise
        self._watch = threading.Thread(target=self._watchdog, name=f"remote-arm{self.ns}", daemon=True)
        self._watch.start()

    @staticmethod
    def _wait(done, end: float) -> None:
        while not done() and time.monotonic() < end:
            time.sleep(0.005)  # and rospy drops what is published before a subscriber connected

    def _subscribe(self) -> None:
        import sensor_msgs.msg as sm
        from crtk_msgs.msg import OperatingState

        self._msgs, rospy = sm, self.rospy
        topics = [("/measured_js", sm.JointState, self._on_js), ("/operating_state", OperatingState, self._on_state)]
        if self.jaw_range is not None:
            topics.append(("/jaw/measured_js", sm.JointState, self._on_jaw))
        self._subs = [rospy.Subscriber(self.ns + t, kind, cb, queue_size=QUEUE, tcp_nodelay=True)
                      for t, kind, cb in topics]

    def _open_publishers(self) -> None:
        from crtk_msgs.msg import StringStamped

        rospy, sm = self.rospy, self._msgs
        self.pub = {"servo_jp": rospy.Publisher(self.ns + "/servo_jp", sm.JointState, queue_size=QUEUE),
                    "state_command": rospy.Publisher(self.ns + "/state_command", StringStamped, queue_size=QUEUE)}
        self._StringStamped = StringStamped
        if self.jaw_range is not None:
            self.pub["jaw/servo_jp"] = rospy.Publisher(self.ns + "/jaw/servo_jp", sm.JointState, queue_size=QUEUE)

    # ------------------------------------------------------------------ rospy's threads
    def _on_js(self, msg) -> None:
        now = time.monotonic()
        s = Sample(tuple(msg.position), tuple(msg.name), msg.header.stamp.to_sec(), now)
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

    def _on_state(self, msg) -> None:
        now = time.monotonic()
        was = self.gate.held
        self.gate.state(msg.state, msg.is_homed, now)
        with self._wake:
            if was is None and self.gate.held is not None:
                self._events.append((now, self.gate.held))
            self._wake.notify()

    def _on_jaw(self, msg) -> None:
        s = Sample(tuple(msg.position), tuple(msg.name), msg.header.stamp.to_sec(), time.monotonic())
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
        return {"namespace": self.ns, "transport": "ros1", "operating_state": h.state, "homed": h.homed,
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
        msg = self._msgs.JointState(name=list(self.names), position=list(out.setpoint))
        self.pub["servo_jp"].publish(_stamp(self.rospy, msg))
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
        msg = self._msgs.JointState(position=[min(max(float(angle), lo), hi)])
        self.pub["jaw/servo_jp"].publish(_stamp(self.rospy, msg))
        return None

    def request_state(self, command: str) -> None:
        """An operator's state command (enable, home, ...): the only way vfi-teleop sends one."""
        if command not in STATE_COMMANDS:
            raise ValueError(f"state_command {command!r}: unknown; allowed: {', '.join(STATE_COMMANDS)}")
        if not self.pub:
            raise ConnectRefused(f"{self.ns}/state_command: not connected; allowed: after connect()")
        self.pub["state_command"].publish(_stamp(self.rospy, self._StringStamped(string=command)))

    def reengage(self) -> str | None:
        """The operator clutched in: commands resume if every check passes (None), else why not."""
        return self.gate.reengage(time.monotonic())

    def close(self) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        for x in self._subs + list(self.pub.values()):
            x.unregister()
        self._subs, self.pub = [], {}
        if self._watch is not None:
            self._watch.join(1.0)
        if self.holder is not None:
            CLAIMS.release("ros1", self.ns, self.holder)


class RemoteMaster:
    """One CRTK master (an MTM, a Touch, a Force Dimension device) under ``ns``."""

    def __init__(self, ns: str, device: str = "mtm", bound: float | None = None, rate: float | None = None,
                 on_sample: Callable[[tuple], None] | None = None):
        self.ns = "/" + ns.strip("/")
        self.on_sample = on_sample  # called from rospy's thread with each good measured_cp (``pose``)
        self.force = ForceLimiter(device, bound, rate)
        self.watch = OperatorWatch()
        self.pose: tuple | None = None  # (position m, wxyz, header stamp s, receive time s)
        self.gripper: float | None = None
        self.clutch = False
        self._lock = threading.Lock()
        self._subs: list = []
        self.pub: dict = {}

    def connect(self) -> None:
        rospy = self.rospy = ros1_node()
        import geometry_msgs.msg as gm
        import sensor_msgs.msg as sm
        import std_msgs.msg as stdm

        self._gm = gm
        sub = [(self.ns + "/measured_cp", gm.PoseStamped, self._on_pose),
               (self.ns + "/gripper/measured_js", sm.JointState, self._on_gripper),
               (CLUTCH, sm.Joy, self._on_clutch), (COAG, sm.Joy, self._on_present),
               (OPERATOR, sm.Joy, self._on_present)]
        self._subs = [rospy.Subscriber(t, k, cb, queue_size=QUEUE, tcp_nodelay=True) for t, k, cb in sub]
        self.pub = {"servo_cf": rospy.Publisher(self.ns + "/body/servo_cf", gm.WrenchStamped, queue_size=QUEUE),
                    "absolute": rospy.Publisher(self.ns + "/body/set_cf_orientation_absolute", stdm.Bool,
                                                queue_size=1, latch=True)}
        self.pub["absolute"].publish(stdm.Bool(data=True))

    def _on_pose(self, msg) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        values = (p.x, p.y, p.z, o.w, o.x, o.y, o.z)
        if not all(math.isfinite(v) for v in values) or abs(math.fsum(v * v for v in values[3:]) - 1.0) > 1e-3:
            return  # not a pose: not a device sample either (the stream counts as stopped)
        now = time.monotonic()
        with self._lock:
            self.pose = pose = ((p.x, p.y, p.z), (o.w, o.x, o.y, o.z), msg.header.stamp.to_sec(), now)
        self.watch.device_sample(now)
        if self.on_sample is not None:
            self.on_sample(pose)

    def _on_gripper(self, msg) -> None:
        if len(msg.position) >= 1 and math.isfinite(msg.position[0]):
            self.gripper = float(msg.position[0])

    def _on_clutch(self, msg) -> None:
        if len(msg.buttons) >= 1 and msg.buttons[0] in (0, 1):
            self.clutch = msg.buttons[0] == 1

    def _on_present(self, msg) -> None:
        if len(msg.buttons) >= 1 and msg.buttons[0] in (0, 1):
            self.watch.operator_present(msg.buttons[0] == 1)

    def driving(self) -> str | None:
        """None while the master drives its robot; else why it stops, as a clutch."""
        return "clutch pressed" if self.clutch else self.watch.driving(time.monotonic())

    def send_force(self, force: Sequence[float], dt: float) -> tuple[tuple[float, float, float], bool]:
        """Eq. (7)'s force (N, the master's base frame) limited, on body/servo_cf; (sent, saturated)."""
        out, saturated = self.force.step(force, dt, engaged=self.driving() is None)
        gm = self._gm
        msg = gm.WrenchStamped(wrench=gm.Wrench(gm.Vector3(*out), gm.Vector3()))
        self.pub["servo_cf"].publish(_stamp(self.rospy, msg))
        return (float(out[0]), float(out[1]), float(out[2])), saturated

    def close(self) -> None:
        for x in self._subs + list(self.pub.values()):
            x.unregister()
        self._subs, self.pub = [], {}
