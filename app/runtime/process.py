"""A session's control loop in a process of its own, behind the ``ControlLoop`` interface.

In the server's process the control thread would share the GIL with the web server, viser and
the render threads; alone in a child process it keeps its 1 ms periods. The parent keeps only
what is static (``scene``, ``rig``: the robots, for drawing) and the child's latest snapshot
and stats; it never runs a Session of its own.

The pipe (a spawned child: the parent has threads, so no fork):

* parent -> child: ``(rid, command)``, a ``commands.Command`` or "pause", "resume", "stop".
  rid 0 (master poses, 20 Hz and up) is not answered; any other rid is answered once the
  child has applied it, between two control periods.
* child -> parent: ``("state", snapshot, stats)`` at the snapshot rate (sent in the period
  after the one that built it, so no period carries both), ``("answer", rid, error,
  snapshot, stats)`` with the state after the command, ``("error", text)`` for an
  unanswered command that failed.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import signal
import threading
import time
from collections.abc import Sequence
from typing import Any

from ..sim.commands import Command, CommandMethods, SetMasterPose
from ..sim.errors import InputError
from ..sim.rig import Rig
from ..sim.scene import Scene, parse_scene
from ..sim.session import Session
from ..sim.snapshot import Snapshot
from .loop import LoopStats, RealtimeLoop

ANSWER_TIMEOUT = 30.0  # s
START_TIMEOUT = 120.0  # s: the child imports, builds its session and loads the compiled kernels
STATS_PERIOD = 0.5  # s: how often the child recomputes its timing statistics
LOOP_OPS = ("pause", "resume", "stop")


class _Child:
    """The child's side: a RealtimeLoop whose inbox is the pipe."""

    def __init__(self, session: Session, conn, snapshot_period: float):
        self.session, self.conn = session, conn
        self.loop = RealtimeLoop(session, self.inbox, self.publish, snapshot_period)
        self._outbox: Snapshot | None = None
        self._stats: tuple[float, LoopStats] = (-1e9, LoopStats())
        conn.send(("state", session.snapshot(), self.stats()))  # ready

    def publish(self, snapshot: Snapshot) -> None:
        self._outbox = snapshot

    def stats(self) -> LoopStats:
        t, cached = self._stats
        now = time.perf_counter()
        if now - t > STATS_PERIOD:
            cached = self.loop.stats()
            self._stats = (now, cached)
        lp = self.loop
        return LoopStats(cached.rate_hz, cached.solve_time_median, cached.step_time_median, lp.late_periods,
                         lp.periods, self.session.failed_solves, lp.paused, lp.realtime_priority)

    def inbox(self, timeout: float) -> None:
        if self._outbox is not None:
            self.conn.send(("state", self._outbox, self.stats()))
            self._outbox = None
        if not self.conn.poll(timeout):
            return
        while self.conn.poll():
            rid, op = self.conn.recv()
            error = self._do(op)
            if rid:
                self.conn.send(("answer", rid, error, self.session.snapshot(), self.stats()))
            elif error is not None:
                self.conn.send(("error", error))

    def _do(self, op: Any) -> str | None:
        try:
            if op == "pause":
                self.loop.paused = True
            elif op == "resume":
                self.loop.paused = False
            elif op == "stop":
                self.loop.stopping.set()
            else:
                self.session.apply(op)
        except Exception as exc:  # noqa: BLE001 - say what failed, keep the loop running
            return f"{getattr(op, 'op', op)} failed: {type(exc).__name__}: {exc}"
        return None


def _child_main(conn, scene: dict, initial: Sequence[Command], snapshot_period: float) -> None:
    """The child process. Ctrl-C in a terminal reaches the whole process group; the parent
    stops the child (or the child ends when the pipe closes), so the child ignores it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    session = Session(parse_scene(scene, "control process"))
    for c in initial:
        session.apply(c)
    try:
        _Child(session, conn, snapshot_period).loop.run()
    except (BrokenPipeError, EOFError, OSError):  # the parent went away
        pass


class ProcessLoop(CommandMethods):
    """``ControlLoop`` with the session in a child process; see the module docstring."""

    realtime = True

    def __init__(self, scene: Scene, initial: Sequence[Command] = (), snapshot_period: float = 1.0 / 60.0):
        self.scene, self.rig = scene, Rig(scene)
        self.snapshot_period = snapshot_period
        self.last_error: str | None = None
        self._initial = list(initial)
        self._snapshot: Snapshot | None = None
        self._stats = LoopStats()
        self._proc = self._conn = None
        self._send_lock = threading.Lock()
        self._ids = itertools.count(1)
        self._answers: dict[int, list] = {}
        self._ready = threading.Event()
        self._dead: str | None = None

    # ------------------------------------------------------------------ ControlLoop
    def start(self) -> ProcessLoop:
        """Start the child and wait for its first state."""
        if self._proc is not None:
            return self
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_child_main, name=f"control-{self.scene.id}", daemon=True,
                                 args=(child, self.scene.model_dump(), self._initial, self.snapshot_period))
        self._proc.start()
        child.close()
        threading.Thread(target=self._read, name="control-process-reader", daemon=True).start()
        if not self._ready.wait(START_TIMEOUT) or self._snapshot is None:
            self.stop()
            raise RuntimeError(f"the control process of {self.scene.id!r} did not start "
                               f"({self._dead or f'no state in {START_TIMEOUT:.0f} s'})")
        return self

    def stop(self) -> None:
        if self._proc is None:
            return
        try:
            self._ask("stop", timeout=5.0)
        except InputError:
            pass
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc = None

    def apply(self, command: Command) -> None:
        if isinstance(command, SetMasterPose):
            self._send(0, command)
        else:
            self._ask(command)

    def snapshot(self) -> Snapshot:
        return self._snapshot

    def stats(self) -> LoopStats:
        return self._stats

    @property
    def paused(self) -> bool:
        return self._stats.paused

    def pause(self) -> None:
        self._ask("pause")

    def resume(self) -> None:
        self._ask("resume")

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    # ------------------------------------------------------------------ the pipe
    def _check_alive(self) -> None:
        if self._dead is not None:
            raise InputError(f"the control process of {self.scene.id!r} stopped ({self._dead})")

    def _send(self, rid: int, op: Any) -> None:
        self._check_alive()
        try:
            with self._send_lock:
                self._conn.send((rid, op))
        except (BrokenPipeError, OSError) as exc:
            self._dead = self._dead or type(exc).__name__
            self._check_alive()

    def _ask(self, op: Any, timeout: float = ANSWER_TIMEOUT) -> None:
        """Send one command or loop operation and wait until the child has applied it."""
        self._check_alive()
        rid = next(self._ids)
        slot = self._answers[rid] = [threading.Event(), None]
        try:
            self._send(rid, op)
            if not slot[0].wait(timeout):
                raise InputError(f"the control process of {self.scene.id!r} did not answer in {timeout} s")
        finally:
            self._answers.pop(rid, None)
        self._check_alive()
        if slot[1] is not None:
            raise InputError(slot[1])

    def _read(self) -> None:
        while True:
            try:
                msg = self._conn.recv()
            except (EOFError, OSError) as exc:
                self._dead = type(exc).__name__
                for slot in list(self._answers.values()):
                    slot[0].set()
                self._ready.set()
                return
            if msg[0] == "state":
                self._snapshot, self._stats = msg[1], msg[2]
                self._ready.set()
            elif msg[0] == "answer":
                _, rid, error, self._snapshot, self._stats = msg
                slot = self._answers.get(rid)
                if slot is not None:
                    slot[1] = error
                    slot[0].set()
            else:
                self.last_error = msg[1]
