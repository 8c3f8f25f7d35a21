"""A session's 1 kHz control loop in a process of its own.

In the console's process the control thread shares the GIL with viser's event loop
and the render thread; with 4 browsers connected, 4-5 % of its 1 ms periods come
late without real-time priority. ``ControlProcess`` runs the same loop
(``RealtimeSession``) in a child process, alone with its GIL, and has the same
interface as ``RealtimeSession``:

* ``session`` is the parent's copy of the Session (the *mirror*). Static things
  (scene, robots, constraint geometry) are read from it as before. Its inputs
  (``set_master_pose``, ``set_clutch``, ``set_params``, ``set_constraint_enabled``,
  ``reset``, ``step``, recording) are sent to the child, which validates and applies
  them between two control periods; the caller waits for the answer (about a
  period), gets the child's InputError if any, and finds the mirror in the child's
  state (``recording.checkpoint``) afterwards.
* ``snapshot()`` is the child's latest snapshot: published at 60 Hz and sent fresh
  with the answer to every command but the gizmo pose. The mirror is brought to the
  child's state with every answer and at 10 Hz (when nobody holds its lock).

Commands and snapshots travel over one ``multiprocessing`` pipe (spawned child:
the parent has threads, so no fork).
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import signal
import threading
import time
from typing import Any

from .realtime import RealtimeSession
from .recording import checkpoint, restore
from .session import InputError, Session

FORWARDED = ("set_master_pose", "set_clutch", "set_params", "set_constraint_enabled", "reset", "step",
             "start_recording", "save_recording")
"""Session methods the mirror sends to the control process instead of running them."""

LIGHT_ANSWERS = ("set_master_pose",)
"""Commands answered with the checkpoint alone; the snapshot follows at the next publish."""

ANSWER_TIMEOUT = 30.0  # s: the first answer waits for the child to start (imports, models)


class _ChildLoop(RealtimeSession):
    """The control loop in the child: between periods it serves the pipe.

    A published snapshot is sent in the next period, with the step-time statistics
    (recomputed at 2 Hz) and, every ``CHECKPOINT_EVERY``-th time, the checkpoint the
    parent's mirror follows; answers to commands carry all three, fresh. So no period
    carries more than a snapshot's worth of extra work (0.17 ms)."""

    CHECKPOINT_EVERY = 6  # 10 Hz at a 60 Hz snapshot rate

    def __init__(self, session: Session, conn, snapshot_period: float):
        super().__init__(session, snapshot_period)
        self.conn = conn
        self._outbox = False
        self._sent = 0
        self._stats_cache: tuple[float, dict] = (-1.0, {})

    def _serve(self) -> None:
        if self._outbox:
            self._outbox = False
            self._sent += 1
            self.conn.send(("state", None, None, self._state(False, self._sent % self.CHECKPOINT_EVERY == 0)))
        while self.conn.poll():
            rid, op, args, kwargs = self.conn.recv()
            error = None
            try:
                if op == "pause":
                    self.pause()
                elif op == "resume":
                    self.resume()
                elif op == "stop":
                    self._stop.set()
                else:
                    getattr(self.session, op)(*args, **kwargs)
            except InputError as exc:
                error = str(exc)
            except Exception as exc:  # noqa: BLE001 - e.g. an unwritable recording path: say it, keep running
                error = f"{op} failed: {type(exc).__name__}: {exc}"
            if op in LIGHT_ANSWERS:  # the 20 Hz gizmo path: the checkpoint only (0.05 ms, not 0.5)
                self.conn.send(("answer", rid, error, (None, None, checkpoint(self.session))))
            else:
                self.conn.send(("answer", rid, error, self._state(True, True)))

    def _idle(self) -> None:
        self.conn.poll(0.005)

    def _publish(self) -> None:
        super()._publish()
        self._outbox = True

    def stats(self) -> dict:
        t, cached = self._stats_cache
        now = time.perf_counter()
        if now - t > 0.5:
            cached = super().stats()
            self._stats_cache = (now, cached)
        return dict(cached, periods=self.periods, late_periods=self.late_periods,
                    failed_solves=self.session.failed_solves, paused=self.paused)

    def _state(self, fresh: bool, with_checkpoint: bool) -> tuple:
        """(snapshot, stats, checkpoint or None); fresh: a snapshot of now (after a command)."""
        with self.session.lock:
            snap = self.session.snapshot() if fresh else self._snapshot
            return snap, self.stats(), checkpoint(self.session) if with_checkpoint else None


def _child_main(conn, scene: dict, start: dict, snapshot_period: float) -> None:
    """The child: Ctrl-C in the terminal reaches the whole process group; the parent stops
    the child (or the child ends when the pipe closes), so the child ignores it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from .scene import parse_scene

    session = Session(parse_scene(scene, "control process"))
    restore(session, start)
    loop = _ChildLoop(session, conn, snapshot_period)
    try:
        loop._loop()
    except (BrokenPipeError, EOFError, OSError):  # the parent went away
        pass


class ControlProcess:
    """``RealtimeSession``'s interface, with the loop in a child process (see the module docstring)."""

    def __init__(self, session: Session, snapshot_period: float = 1.0 / 60.0):
        self.session = session
        self.snapshot_period = snapshot_period
        self._snapshot = session.snapshot()
        self._stats: dict[str, Any] = {"rate_hz": 0.0, "solve_time_median": 0.0, "step_time_median": 0.0,
                                       "late_periods": 0, "periods": 0, "failed_solves": session.failed_solves,
                                       "paused": False, "realtime_priority": False}
        self._paused = False
        self._proc = None
        self._conn = None
        self._send_lock = threading.Lock()
        self._ids = itertools.count(1)
        self._answers: dict[int, list] = {}
        self._local = threading.local()  # set while this thread restores the mirror
        self._dead: str | None = None
        for name in FORWARDED:
            setattr(session, name, self._forwarder(name, getattr(session, name)))
        own_snapshot = session.snapshot
        session.snapshot = lambda: self._snapshot if self._proc is not None else own_snapshot()

    # ------------------------------------------------------------------ RealtimeSession's interface
    @property
    def periods(self) -> int:
        return self._stats["periods"]

    @property
    def late_periods(self) -> int:
        return self._stats["late_periods"]

    @property
    def realtime_priority(self) -> bool:
        return self._stats["realtime_priority"]

    def start(self) -> ControlProcess:
        if self._proc is None:
            ctx = mp.get_context("spawn")
            self._conn, child = ctx.Pipe()
            self._proc = ctx.Process(target=_child_main, name=f"control-{self.session.scene.id}", daemon=True,
                                     args=(child, self.session.scene.model_dump(), checkpoint(self.session),
                                           self.snapshot_period))
            self._proc.start()
            child.close()
            threading.Thread(target=self._read, name="control-process-reader", daemon=True).start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        if self._proc is None:
            return
        try:
            self._ask("stop", timeout=timeout)
        except InputError:
            pass
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc = None

    def pause(self) -> None:
        self._ask("pause")
        self._paused = True

    def resume(self) -> None:
        self._ask("resume")
        self._paused = False

    @property
    def paused(self) -> bool:
        return self._paused

    def snapshot(self) -> dict:
        """The child's latest state: published at 60 Hz, and fresh after every command."""
        return self.session.snapshot()

    def stats(self) -> dict:
        return dict(self._stats, paused=self._paused)

    # ------------------------------------------------------------------ the pipe
    def _forwarder(self, name: str, local):
        def forward(*args, **kwargs):
            if getattr(self._local, "restoring", False) or self._proc is None:
                return local(*args, **kwargs)  # restoring the mirror, or not started: run here
            self._ask(name, args, kwargs)

        forward.__doc__ = local.__doc__
        return forward

    def _ask(self, op: str, args: tuple = (), kwargs: dict | None = None, timeout: float = ANSWER_TIMEOUT) -> None:
        """Send one command, wait for the child's answer, bring the mirror to its state."""
        if self._dead is not None:
            raise InputError(f"the control process of {self.session.scene.id!r} stopped ({self._dead})")
        rid = next(self._ids)
        slot = self._answers[rid] = [threading.Event(), None]
        with self._send_lock:
            self._conn.send((rid, op, args, kwargs or {}))
        if not slot[0].wait(timeout):
            self._answers.pop(rid, None)
            raise InputError(f"the control process of {self.session.scene.id!r} did not answer {op!r} in {timeout} s")
        self._answers.pop(rid, None)
        if slot[1] is None:
            raise InputError(f"the control process of {self.session.scene.id!r} stopped ({self._dead})")
        error, state = slot[1]
        with self.session.lock:
            self._take(state)
        if error is not None:
            raise InputError(error)

    def _read(self) -> None:
        while True:
            try:
                kind, rid, error, state = self._conn.recv()
            except (EOFError, OSError) as exc:
                self._dead = type(exc).__name__
                for slot in list(self._answers.values()):
                    slot[0].set()
                return
            if kind == "answer":
                slot = self._answers.get(rid)
                if slot is not None:
                    slot[1] = (error, state)
                    slot[0].set()
            elif self.session.lock.acquire(blocking=False):  # a periodic state; skipped while busy
                try:
                    self._take(state)
                finally:
                    self.session.lock.release()

    def _take(self, state: tuple) -> None:
        snapshot, stats, cp = state
        if cp is not None:
            self._local.restoring = True
            try:
                restore(self.session, cp)
            finally:
                self._local.restoring = False
        if snapshot is not None:
            self._snapshot, self._stats = snapshot, stats


def start_control(session: Session, process: bool) -> ControlProcess | RealtimeSession:
    """The session's control loop, started: in a process of its own, or a thread."""
    return (ControlProcess(session) if process else RealtimeSession(session)).start()


def in_process_like(rt: ControlProcess | RealtimeSession) -> bool:
    """Does ``rt`` run its loop in a process of its own (so its successor should too)?"""
    return isinstance(rt, ControlProcess)


def wait_until_running(rt: ControlProcess | RealtimeSession, timeout: float = 30.0) -> None:
    """Block until the control loop has published a state (a started ControlProcess takes
    a second or two to import and build its session)."""
    end = time.monotonic() + timeout
    while isinstance(rt, ControlProcess) and rt.periods == 0 and time.monotonic() < end:
        time.sleep(0.01)
