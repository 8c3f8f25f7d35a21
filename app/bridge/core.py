"""The bridge between a session and a ROS graph, whatever the transport (``ros1``, ``ros2``).

A client of a session, like a device: it reads every control period's row from the session's
period ring (``runtime.ring``), publishes the CRTK state of each robot and master from the
latest row at ``rate`` Hz (operating states when they change), and turns the messages it
receives into the session's commands (``sim.scripted`` for the robots, ``sim.commands`` for the
masters), checked by the same builders as the API: a refused one is said on the robot's
``error`` topic and changes nothing.

The topics are the dVRK's contract (``contract``; ``arm``: a robot's commands and dvrk_python's arm
topics; ``teleop``: the masters, teleop pairs, console, pedals and system). Streamed commands
(servo_cp, servo_jp, servo_jr, jaw/servo_jp, master poses) go to the loop without waiting
(``ControlLoop.stream``), one waiting per topic at most (depth one); move and state commands wait in
a bounded queue (``queueing``) for one worker that applies each (a refusal is reported; a full queue
is said on ``warning``). Header stamps are the transport's clock (wall time: what
crtk_python_client compares its own clock with), not the session's simulated time.

The transport (``ros1``, ``ros2``) is a ``transport.Transport``: publishers and subscriptions
of message kinds, its clock, its events.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..recording.channels import WORLD
from ..runtime import LoopUnavailable
from ..sim import scripted
from ..sim.errors import InputError
from . import naming
from .arm import ArmTopics
from .contract import QUEUED
from .queueing import CommandQueue
from .teleop import TeleopTopics
from .transport import Transport

DEFAULT_RATE = 200.0  # Hz
POLL = 0.0002  # s between looks at the ring when no row came
CHECK_EVERY = 0.1  # s: the session's control state and existence
HEARTBEAT = 1.0  # s: operating_state at least this often
ERROR_REPEAT = 1.0  # s: the same error is said again at most this often


@dataclass
class Counters:
    """What the bridge did (for the benchmark and the status line)."""

    published: dict[str, int] = field(default_factory=dict)  # topic -> messages
    received: dict[str, int] = field(default_factory=dict)  # topic -> messages
    refused: int = 0
    rows: int = 0
    lost_rows: int = 0

    def count(self, table: dict[str, int], topic: str) -> None:
        table[topic] = table.get(topic, 0) + 1


class _Fields:
    """Where the bridge's values sit in a period row (the records of ``PeriodLayout``)."""

    def __init__(self, layout, rs, ms, scene):
        self.time = layout.head.time.start
        self.robot = [layout.robot(r.robot) for r in rs]
        self.op = [(sc.operating_state.start, sc.busy.start, sc.homed.start)
                   for sc in (layout.scripted(r.robot) for r in rs)]
        self.master = {m.master: (f.force, f.jaw.start, f.jaw_command.start)
                       for m, f in ((m, layout.master(m.master)) for m in ms)}
        self.master_state = {m.master: layout.master(m.master).state.start for m in ms}
        self.master_wxyz = {m.master: layout.master(m.master).wxyz for m in ms}
        self.constraints = [(c.id, c.kind, f.enabled.start, f.distance.start, f.safe_distance.start,
                             f.violation.start) for c, f in ((c, layout.constraint(c.id)) for c in scene.constraints)]


class Bridge(ArmTopics, TeleopTopics):
    """One session on one transport (module docstring). ``lookup()``: the session's control
    loop now (None once the session is gone); ``say(line)``: where the bridge's own lines go."""

    def __init__(self, transport: Transport, lookup: Callable[[], object | None], session_id: str,
                 mapping: dict[str, str] | None = None, rate: float = DEFAULT_RATE,
                 say: Callable[[str], None] = print):
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"--rate: {rate!r} is not a publish rate; allowed: a number of Hz > 0")
        self.transport, self.lookup, self.session_id = transport, lookup, session_id
        self.mapping, self.rate, self.say = dict(mapping or {}), rate, say
        self.counters = Counters()
        self.loop = None
        self.reader = None
        self.commands: CommandQueue | None = None
        self._lock = threading.Lock()  # attach/detach against the callbacks
        self._errors: dict[tuple[str, str, str], float] = {}  # (ns, topic, text) -> when last said
        self._control: tuple[str, int] | None = None  # the loop's (state, restarts) last said
        self._next_pub = -math.inf  # the session time (s) the next periodic publication is due at
        self._missing: set[str] = set()  # contract topics the transport cannot carry

    # ------------------------------------------------------------------ attach
    def attach(self, loop) -> None:
        """Open every topic of ``loop``'s scene and start reading its rows."""
        scene, rig = loop.scene, loop.rig
        st = loop.control()
        self._control = (st.state, st.restarts)  # what the loop is at attach: nothing to say yet
        rs, ms = naming.names(scene, rig.robots, self.mapping)
        self.robots, self.masters = rs, ms
        self.by_robot = {r.robot: r for r in rs}
        self.fields = _Fields(loop.period_layout, rs, ms, scene)
        t = self.transport
        table = [(topic, row) for topic, row in naming.topic_table(rs, ms) if self._carried(row)]
        self.pub = {topic: t.publisher(topic, row.kind, latch=row.latch) for topic, row in table if row.way == "out"}
        self._last_op: list[tuple | None] = [None] * len(rs)
        self._op_sent = [0.0] * len(rs)
        self._force_busy = [False] * len(rs)
        self._gripper: dict[str, float] = {}
        self._q: dict[str, list[float]] = {}
        self._warned: set[tuple[str, str]] = set()
        self._mtm_frame = {m.master: f"{m.ns}_base" for m in ms}
        self._jaw_range = {r.robot: rig.jaw_range(r.index) for r in rs if r.jaw}
        self._next_pub = -math.inf  # the session time (s) the next periodic publication is due at
        with self._lock:
            self.loop = loop
            self.reader = loop.period_ring.reader()
        self.commands = CommandQueue(lambda text: self._queue_full(self._robot_named(text), text))
        stamp = t.now_ns()
        self._arm_attach(rs, rig, stamp)
        self._teleop_attach(scene, ms, stamp)
        self._open_inputs(table)
        for r in rs:
            self.status(r, f"bridged to session {self.session_id!r}: robot {r.robot!r} of scene {scene.id!r}")
        if self._missing:
            self.status_all(f"not opened on {t.name} (no message kind there yet): {', '.join(sorted(self._missing))}")

    def _queue_full(self, r, text: str) -> None:
        self.counters.refused += 1
        self.warn(r, text, once=False)

    def _carried(self, row) -> bool:
        """Whether the transport carries the row's kind (a transport without every kind has ``carries``)."""
        carries = getattr(self.transport, "carries", None)
        if carries is None or carries(row.way, row.kind):
            return True
        self._missing.add(row.name)
        return False

    def _open_inputs(self, table) -> None:
        """Every subscription and service of the table, each to its callback."""
        own = {f"/{r.ns}/{name}": fn for r in self.robots for name, fn in {**self._robot_handlers(r),
                                                                            **self._arm_handlers(r)}.items()}
        for topic in [f"/{r.ns}/{name}" for r in self.robots for name in QUEUED]:
            fn = own.get(topic)
            if fn is not None:  # into the bounded queue (``queueing``); full: said on warning
                own[topic] = lambda d, topic=topic, fn=fn: self.commands.put(topic, lambda: fn(d))
        own.update(self._teleop_handlers())
        services = {f"/{r.ns}/{name}": fn for r in self.robots for name, fn in self._arm_services(r).items()}
        for topic, row in table:
            if row.way == "in":
                self.transport.subscribe(topic, row.kind, own[topic], row.queue)
            elif row.way == "service":
                self.transport.service(topic, row.kind, services[topic])

    def _robot_named(self, text: str):
        """The robot whose namespace a queue message's topic starts with (the first robot otherwise)."""
        return next((r for r in self.robots if text.startswith(f"/{r.ns}/")), self.robots[0])

    def detach(self) -> None:
        if self.commands is not None:
            self.commands.close()
            self.commands = None
        with self._lock:
            if self.reader is not None:
                try:
                    self.reader.close()
                except Exception:  # noqa: BLE001 - the ring of a stopped loop is gone with it
                    pass
            self.loop = self.reader = None
        self.transport.reset()

    # ------------------------------------------------------------------ run
    def run(self, stop: threading.Event) -> str:
        """Bridge until ``stop`` is set or the session is gone; why it ended."""
        loop = self.lookup()
        if loop is None:
            return f"session {self.session_id!r} does not exist"
        self.attach(loop)
        next_check = 0.0
        try:
            while not stop.is_set():
                now = time.monotonic()
                if now >= next_check:
                    next_check = now + CHECK_EVERY
                    ended = self._check_session()
                    if ended:
                        return ended
                    self._relay_events()
                if not self._step():
                    time.sleep(POLL)
            return "stopped"
        finally:
            self.detach()

    def _check_session(self) -> str | None:
        """The session gone (None: still there); a switched scene re-attaches; a restart is said."""
        loop = self.lookup()
        if loop is None:
            self.status_all(f"session {self.session_id!r} was deleted; the bridge stops")
            return f"session {self.session_id!r} was deleted"
        if loop is not self.loop:
            self.status_all(f"session {self.session_id!r} switched to scene {loop.scene.id!r}: re-bridging")
            self.detach()
            self.attach(loop)
            return None
        st = loop.control()
        seen = (st.state, st.restarts)
        if seen != self._control:
            # a restart done between two checks (it takes ~0.1 s) shows only in the restart count: say both
            if st.state == "running" and self._control is not None and st.restarts > self._control[1] \
                    and self._control[0] != "restarting":
                self.status_all(self._status_text("restarting", st.last_error))
            self._control = seen
            self.status_all(self._status_text(st.state, st.last_error))
        return None

    @staticmethod
    def _status_text(state: str, why: str | None) -> str:
        why = why or ""
        return {"running": "the session's control loop runs again",
                "restarting": f"the session's control loop is restarting ({why}); it continues from its last state",
                "failed": f"the session's control loop failed ({why}); a reset of the session starts it again"}[state]

    def _relay_events(self) -> None:
        for text in self.transport.events():
            self.say(text)
            self.status_all(text)

    def _step(self) -> bool:
        """Take the rows written since the last look; publish; False when none came."""
        try:
            rows = self.reader.take()
        except (TypeError, AttributeError):  # the ring closed under us (the session is being deleted)
            return False
        if not len(rows):
            return False
        self.counters.rows += len(rows)
        self.counters.lost_rows = self.reader.lost
        now = self.transport.now_ns()
        changes = [c for row in rows for c in self._operating_states(row)]
        row = rows[-1]
        t = float(row[self.fields.time])
        if self._due(t) or changes:
            self.publish_state(row, now)  # before a change of state: a client told "idle" has the final setpoint
        wall = time.monotonic()
        for i, st in changes:
            self._publish_op(i, now, st, wall)
        return True

    def _due(self, t: float) -> bool:
        """Whether the row of session time ``t`` is published: deadlines 1/rate s apart on a fixed
        grid, so a look that comes late (rows taken two at a time) publishes and the next deadline
        stays where it was (publishing from the late row's time instead lost ~5 % of 500 Hz); the
        grid starts again at ``t`` when the session's time went back or the bridge fell behind."""
        period = 1.0 / self.rate
        if t < self._next_pub - 1.5 * period or t > self._next_pub + 2.0 * period:
            self._next_pub = t
        if t < self._next_pub - 1e-3 * period:
            return False
        self._next_pub += period
        return True

    # ------------------------------------------------------------------ out
    def _send(self, topic: str, *values) -> None:
        pub = self.pub.get(topic)
        if pub is not None:  # None: a kind the transport does not carry (said at attach)
            pub(*values)
            self.counters.count(self.counters.published, topic)

    def heard(self, topic: str) -> bool:
        """Whether a message on ``topic`` reaches anyone (a transport's publisher may tell: ``heard``)."""
        pub = self.pub.get(topic)
        return pub is not None and getattr(pub, "heard", lambda: True)()

    def publish_state(self, row: np.ndarray, stamp: int) -> None:
        """Every periodic topic from one period row."""
        f = self.fields
        robots = self.loop.rig.robots
        for r, sl in zip(self.robots, f.robot):
            ns = f"/{r.ns}/"
            q, qd = row[sl.q].tolist(), row[sl.q_dot].tolist()
            self._q[r.robot] = q
            self.publish_arm(r, sl, row, stamp, robots[r.index])
            self._send(ns + "measured_js", stamp, r.joints, q, qd)
            self._send(ns + "measured_cp", stamp, WORLD, row[sl.tip_position].tolist(), row[sl.tip_wxyz].tolist())
            self._send(ns + "setpoint_js", stamp, r.joints, q, qd)
            self._send(ns + "setpoint_cp", stamp, WORLD, row[sl.desired_position].tolist(),
                       row[sl.desired_wxyz].tolist())
            if r.jaw:
                _, jaw, jaw_cmd = f.master[r.master]
                self._send(ns + "jaw/measured_js", stamp, (r.jaw,), [float(row[jaw])], [])
                self._send(ns + "jaw/setpoint_js", stamp, (r.jaw,), [float(row[jaw_cmd])], [])
        for m in self.masters:
            force = row[f.master[m.master][0]].tolist()
            frame = self._mtm_frame[m.master]
            self._send(f"/{m.ns}/servo_cf", stamp, frame, force)
            self._send(f"/{m.ns}/spatial/servo_cf", stamp, frame, force)
        self.publish_teleop(row, stamp)
        self._send(naming.CONSTRAINTS_TOPIC, stamp, [(cid, kind, bool(row[e] != 0.0), float(row[d]), float(row[s]),
                                                      float(row[v])) for cid, kind, e, d, s, v in f.constraints])

    def _operating_states(self, row: np.ndarray) -> list[tuple[int, tuple]]:
        """Each robot's operating state to say after this row: when it changed (and every
        HEARTBEAT s); after a move command, one saying busy first, so that a client waiting for
        busy then idle sees both."""
        wall = time.monotonic()
        out = []
        for i, (o, b, h) in enumerate(self.fields.op):
            cur = (scripted.OPERATING_STATES[int(row[o])], bool(row[h] != 0.0), bool(row[b] != 0.0))
            if self._force_busy[i]:
                self._force_busy[i] = False
                cur = (cur[0], cur[1], True)
            elif cur == self._last_op[i] and wall - self._op_sent[i] < HEARTBEAT:
                continue
            self._last_op[i], self._op_sent[i] = cur, wall
            out.append((i, cur))
        return out

    def _publish_op(self, i: int, stamp: int, st: tuple, wall: float) -> None:
        self._send(f"/{self.robots[i].ns}/operating_state", stamp, *st)

    def status(self, r, text: str) -> None:
        self._send(f"/{r.ns}/status", f"{r.ns}: {text}")

    def status_all(self, text: str) -> None:
        for r in self.robots:
            self.status(r, text)

    def warn(self, r, text: str, once: bool = False) -> None:
        """Say on the robot's warning topic what the simulation does not do or what was dropped (``once``:
        only the first time; else the same text at most every ERROR_REPEAT s)."""
        if once:
            if (r.ns, text) in self._warned:
                return
            self._warned.add((r.ns, text))
            self._send(f"/{r.ns}/warning", f"{r.ns}: {text}")
        else:
            self._limited(r, "warning", text)

    def error(self, r, text: str) -> None:
        """Say a refusal on the robot's error topic (the same one at most every ERROR_REPEAT s)."""
        self.counters.refused += 1
        self._limited(r, "error", text)

    def _limited(self, r, topic: str, text: str) -> None:
        now = time.monotonic()
        key = (r.ns, topic, text)
        if now - self._errors.get(key, -math.inf) < ERROR_REPEAT:
            return
        self._errors[key] = now
        if len(self._errors) > 1000:
            self._errors.clear()
        self._send(f"/{r.ns}/{topic}", f"{r.ns}: {text}")

    # ------------------------------------------------------------------ in
    def _command(self, r, topic: str, build: Callable[[object], object], streamed: bool) -> bool:
        """Build a command against the loop now and hand it over; a refusal goes to ``error``."""
        self.counters.count(self.counters.received, f"/{r.ns}/{topic}")
        loop = self.loop
        if loop is None:
            return False
        try:
            c = build(loop)
            if streamed:
                self._require_enabled(r, topic)
                loop.stream(c)
            else:
                loop.apply(c)
            return True
        except (InputError, LoopUnavailable, ValueError, TypeError, KeyError, IndexError) as exc:
            text = str(exc)  # a builder's message names its field (and sometimes the command)
            self.error(r, text if text.startswith(f"{topic}:") else f"{topic}: {text}")
        return False

    def _require_enabled(self, r, topic: str) -> None:
        """A streamed command is refused here, not in the control loop (which does not answer it)."""
        last = self._last_op[r.index]
        if last is not None and last[0] != "ENABLED":
            raise InputError(f"robot {r.robot!r} is {last[0]}; allowed: motion commands while ENABLED "
                             "(state_command enable or resume)")
