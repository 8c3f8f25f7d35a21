"""A session's control loop in a process of its own, supervised, behind ``ControlLoop``.

In the server's process the control thread would share the GIL with the web server, viser and
the render threads; alone in a child process it keeps its 1 ms periods. The parent keeps only
what is static (``scene``, ``rig``: the robots, for drawing) and the child's latest snapshot,
stats and checkpoint; it never runs a Session of its own.

Supervision. With every snapshot the child sends a checkpoint of the session
(``Session.checkpoint``: everything a step depends on, bit for bit) one step after it (the
step that measured the snapshot's constraint states). When the child
dies (killed, crashed, or silent for ``HANG_AFTER`` s) the parent starts a new one from the
last checkpoint and sends again the latest pose of each master. The robots continue from the
state everyone last saw: nothing jumps back, and no published step is integrated twice (the
steps the dead child made after its last snapshot were never shown and are dropped).
``MAX_CRASHES`` deaths within ``CRASH_WINDOW`` s mark the loop ``failed``; a reset starts it
again from the scene's start. While it is not running, commands raise LoopUnavailable.

Control processes are forked by a fork server whose preload (``warm``) has imported the
session and loaded the compiled kernels, so a restart takes ~0.1 s (a spawned interpreter
needs seconds to import them).

The pipe (the parent has threads, so a child is never forked from it):

* parent -> child: ``(rid, command)``, a ``commands.Command`` or "pause", "resume", "stop".
  rid 0 (master poses, 20 Hz and up) is not answered; any other rid is answered once the
  child has applied it, between two control periods.
* child -> parent: ``("state", snapshot, stats, checkpoint, log)`` at the snapshot rate, sent
  at the start of the period after the one that completed the snapshot, before any input is
  applied (so the checkpoint is the state one step after the snapshot's, and no period
  carries two of the costs);
  ``("answer", rid, error, snapshot, stats, checkpoint, log)`` with the state after the
  command. ``log``: while an input log is recorded (``start_log``), the commands applied
  since the last message, up to the checkpoint's step (None otherwise; see ``inputlog``);
  ``("beat", stats)`` every ``BEAT_PERIOD`` s when nothing else was sent (paused);
  ``("error", text)`` for an unanswered command that failed; ``("crash", text)`` before the
  child exits on an exception.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import multiprocessing as mp
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

from ..sim.commands import Command, Reset, SetMasterPose
from ..sim.methods import CommandMethods
from ..sim.period import PeriodLayout
from ..sim.errors import InputError
from ..sim.rig import Rig
from ..sim.scene import Scene
from ..sim.snapshot import Snapshot
from .child import child_main
from .client import ControlStatus, LoopUnavailable
from .inputlog import InputLog, LogTake
from .loop import LoopStats, priority_wanted
from .stream import PeriodRing

log = logging.getLogger("vfi_teleop.control")

ANSWER_TIMEOUT = 30.0  # s
START_TIMEOUT = 120.0  # s: the first start on a machine compiles the kernels
HANG_AFTER = 5.0  # s: a child silent this long is killed and restarted
STALE_AFTER = 0.5  # s: stats older than this report rate 0
MAX_CRASHES = 3
CRASH_WINDOW = 60.0  # s
RETRY_AFTER = 1.0  # s: what a command refused during a restart is told
_context: Any = None


def control_context():
    """The multiprocessing context of control processes: the fork server, preloaded with
    ``warm`` (spawn where the platform has no fork server)."""
    global _context
    if _context is None:
        if "forkserver" in mp.get_all_start_methods():
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload([f"{__package__}.warm"])
        else:  # pragma: no cover - Windows
            ctx = mp.get_context("spawn")
        _context = ctx
    return _context


def _exit_reason(proc) -> str:
    proc.join(1.0)
    code = proc.exitcode
    if code is None:
        return "closed its pipe"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


class ProcessLoop(CommandMethods):
    """``ControlLoop`` with the session in a supervised child process; see the module docstring."""

    realtime = True

    def __init__(self, scene: Scene, initial: Sequence[Command] = (), snapshot_period: float = 1.0 / 60.0):
        self.scene, self.rig = scene, Rig(scene)
        self.period_layout = PeriodLayout.for_scene(scene, self.rig.robots)
        # every child writes here, restarts too; each commit signalled on a pipe whose write end the child gets
        self._signal = control_context().Pipe(duplex=False)
        for c in self._signal:
            os.set_blocking(c.fileno(), False)
        self.period_ring = PeriodRing.shared(self.period_layout.size, signal_fd=self._signal[0].fileno())
        self.snapshot_period = snapshot_period
        self.command_error: str | None = None  # the last unanswered command that failed
        self._initial = list(initial)
        self._snapshot: Snapshot | None = None
        self._stats = LoopStats()
        self._checkpoint: dict | None = None
        self._heard = time.monotonic()
        self._proc = self._conn = None
        self._lock = threading.RLock()  # status, answers, pipe replacement
        self._send_lock = threading.Lock()
        self._ids = itertools.count(1)
        self._answers: dict[int, list] = {}
        self._status = ControlStatus()
        self._crashes: deque[float] = deque()
        self._crash_text: str | None = None
        self._poses: dict[str, SetMasterPose] = {}  # the latest pose sent per master since the last reset
        self._fresh: list[Command] | None = None  # the next start is from the scene's start with these
        self._revive = threading.Event()  # a reset of a failed loop, or stop
        self._running = threading.Condition(self._lock)
        self._stopping = False
        self._supervisor: threading.Thread | None = None
        self._input_log: InputLog | None = None

    # ------------------------------------------------------------------ ControlLoop
    def start(self) -> ProcessLoop:
        """Start the child, wait for its first state, and supervise it."""
        if self._supervisor is not None:
            return self
        self._launch(self._initial, None, False)
        self._status = ControlStatus(pid=self._proc.pid)
        self._supervisor = threading.Thread(target=self._supervise, name=f"control-supervisor-{self.scene.id}",
                                            daemon=True)
        self._supervisor.start()
        return self

    def stop(self) -> None:
        if self._supervisor is None:
            return
        self._end_log("the session's control loop stopped")
        self._stopping = True
        self._revive.set()
        try:
            self._ask("stop", timeout=5.0)
        except (InputError, LoopUnavailable):
            pass
        self._supervisor.join(10.0)
        self._supervisor = None
        proc = self._proc  # the last child, also one started while stopping
        if proc is not None:
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
        self.period_ring.close(unlink=True)
        for c in self._signal:
            c.close()

    def apply(self, command: Command) -> None:
        if isinstance(command, Reset):
            self._end_log("the session was reset")
        if isinstance(command, Reset) and self._status.state == "failed":
            self._start_fresh(command)
        elif isinstance(command, SetMasterPose):
            # a restart resends the pose only: the clutch and jaw of a device sample are in the checkpoint
            plain = command.jaw is None and command.clutch is None
            self._poses[command.name] = command if plain else dataclasses.replace(command, jaw=None, clutch=None)
            self._send(0, command)
        else:
            if isinstance(command, Reset):
                self._poses.clear()
            self._ask(command)

    def stream(self, command: Command) -> None:
        """Hand a streamed command (a script's servo_cp at hundreds a second) to the child
        without waiting for its answer, as a master pose is: applied before the next period.
        An answer would cost the child a snapshot and a checkpoint per command; a refusal in
        the child is kept in ``command_error`` instead (check what you can before sending)."""
        self._send(0, command)

    def snapshot(self) -> Snapshot:
        return self._snapshot

    def stats(self) -> LoopStats:
        st = self._stats
        if self._status.state != "running" or st.paused or time.monotonic() - self._heard > STALE_AFTER:
            st = dataclasses.replace(st, rate_hz=0.0)
        return st

    def control(self) -> ControlStatus:
        return self._status

    @property
    def paused(self) -> bool:
        return self._stats.paused

    def pause(self) -> None:
        self._ask("pause")

    def resume(self) -> None:
        self._ask("resume")

    @property
    def pid(self) -> int | None:
        return self._status.pid

    # ------------------------------------------------------------------ input log
    def start_log(self) -> dict:
        """Log every command in the child from now on (a recording); the checkpoint it starts from."""
        with self._lock:
            if self._input_log is not None and self._input_log.ended is None:
                raise RuntimeError("the input log is already being recorded")
            log = self._input_log = InputLog(-1)  # takes the commands of the answer on
        try:
            start = self._ask("start_log")
        except BaseException:
            log.end("it did not start", self.period_ring.count)
            raise
        return start

    def take_log(self) -> LogTake:
        if self._input_log is None:
            raise RuntimeError("no input log was started")
        return self._input_log.take()

    def stop_log(self) -> LogTake:
        self._end_log("the recording was stopped")
        return self.take_log()

    def _end_log(self, reason: str) -> None:
        """The child's last commands (or, while it is down, those up to the last checkpoint),
        then the log ends."""
        log = self._input_log
        if log is None or log.ended is not None:
            return
        try:
            self._ask("stop_log", timeout=5.0)
        except (InputError, LoopUnavailable):
            pass
        log.end(reason, self.period_ring.count)

    # ------------------------------------------------------------------ starting
    def _launch(self, initial: Sequence[Command], checkpoint: dict | None, paused: bool) -> None:
        """Fork a child (from ``checkpoint`` if given, then ``initial``) and wait for its first state."""
        ctx = control_context()
        conn, child = ctx.Pipe()
        proc = ctx.Process(target=child_main, name=f"control-{self.scene.id}", daemon=True,
                           args=(child, self.scene.model_dump(), list(initial), self.snapshot_period, checkpoint,
                                 paused, priority_wanted(),
                                 (self.period_ring.name, self.period_ring.size, self.period_ring.capacity),
                                 self._input_log is not None and self._input_log.ended is None,
                                 self._signal[1]))
        proc.start()
        child.close()
        answered = conn.poll(START_TIMEOUT)
        try:
            msg = conn.recv() if answered else None
        except (EOFError, OSError):
            msg = None
        if msg is None or msg[0] != "state":
            if msg is not None and msg[0] == "crash":
                why = msg[1]
            else:
                why = _exit_reason(proc) if answered else f"no state in {START_TIMEOUT:.0f} s"
            proc.kill()
            conn.close()
            raise RuntimeError(f"the control process of {self.scene.id!r} did not start ({why})")
        with self._lock:
            old = self._conn
            with self._send_lock:
                self._proc, self._conn = proc, conn
            self._take_state(*msg[1:5])
        if old is not None:
            old.close()

    def _start_fresh(self, command: Reset) -> None:
        """A reset of a failed loop: start it again from the scene's start, then ``command``."""
        with self._lock:
            self._fresh = [command]
            self._crashes.clear()
            self._poses.clear()
            self._revive.set()
            self._running.wait_for(lambda: self._fresh is None or self._stopping, START_TIMEOUT)
        if self._status.state != "running":
            raise self._unavailable()

    # ------------------------------------------------------------------ supervision
    def _supervise(self) -> None:
        while not self._stopping:
            reason = self._pump(self._conn, self._proc)
            if self._stopping:
                return
            self._died(reason)
            self._relaunch()

    def _pump(self, conn, proc) -> str:
        """Read the child's messages until it dies; why it died."""
        while True:
            try:
                if not conn.poll(HANG_AFTER):
                    proc.kill()
                    return f"did not answer for {HANG_AFTER:.0f} s and was killed"
                msg = conn.recv()
            except (EOFError, OSError):
                text, self._crash_text = self._crash_text, None
                return f"stopped on {text}" if text else _exit_reason(proc)
            self._receive(msg)

    def _receive(self, msg: tuple) -> None:
        kind = msg[0]
        if kind == "state":
            self._take_state(*msg[1:5])
        elif kind == "answer":
            _, rid, error, snap, stats, checkpoint, log = msg
            self._take_state(snap, stats, checkpoint, log)
            slot = self._answers.get(rid)
            if slot is not None:
                slot[1], slot[2] = error, checkpoint
                slot[0].set()
        elif kind == "beat":
            self._stats, self._heard = msg[1], time.monotonic()
        elif kind == "crash":
            self._crash_text = msg[1]
        else:
            self.command_error = msg[1]

    def _take_state(self, snap: Snapshot, stats: LoopStats, checkpoint: dict, log: list | None = None) -> None:
        self._snapshot, self._stats, self._checkpoint = snap, stats, checkpoint
        self._heard = time.monotonic()
        if log is not None and self._input_log is not None:
            self._input_log.add(log, checkpoint["steps"])

    def _died(self, reason: str) -> None:
        now = time.monotonic()
        with self._lock:
            self._crashes.append(now)
            while self._crashes and now - self._crashes[0] > CRASH_WINDOW:
                self._crashes.popleft()
            failed = len(self._crashes) >= MAX_CRASHES
            error = f"the control process {reason}"
            if failed:
                error += f" ({len(self._crashes)} times within {CRASH_WINDOW:.0f} s)"
            self._status = dataclasses.replace(self._status, state="failed" if failed else "restarting",
                                               last_error=error, pid=None)
            for slot in self._answers.values():
                slot[0].set()  # their commands may be lost: _ask says so
        log.warning("session loop %r: %s; %s", self.scene.id, error, "failed" if failed else "restarting")

    def _relaunch(self) -> None:
        """Start a new child: from the last checkpoint, or, after a reset of a failed loop, from
        the scene's start. While failed, first wait for that reset."""
        while not self._stopping:
            fresh = self._fresh
            if self._status.state == "failed" and fresh is None:
                self._revive.wait()
                self._revive.clear()
                continue
            try:
                if fresh is not None:
                    self._launch(fresh, None, False)
                else:
                    self._launch(self._unseen_poses(), self._checkpoint, self._stats.paused)
            except (RuntimeError, OSError) as exc:
                self._died(f"could not be restarted: {exc}")
                if self._status.state == "failed":
                    self._settle_fresh()  # a reset waiting on this start learns it failed
                continue
            with self._lock:
                self._status = dataclasses.replace(self._status, state="running", restarts=self._status.restarts + 1,
                                                   pid=self._proc.pid)
            self._settle_fresh()
            return

    def _unseen_poses(self) -> list[SetMasterPose]:
        """The latest pose of each master that the last checkpoint does not hold already (sent
        after it: the dead child applied it, its successor must too; the others would count twice)."""
        held = (self._checkpoint or {}).get("masters", {})
        return [c for n, c in self._poses.items()
                if n not in held or (list(c.position), list(c.wxyz)) != (held[n]["position"], held[n]["wxyz"])]

    def _settle_fresh(self) -> None:
        with self._lock:
            self._fresh = None
            self._running.notify_all()

    # ------------------------------------------------------------------ the pipe
    def _unavailable(self, doing: str = "") -> LoopUnavailable:
        st = self._status
        if st.state == "failed":
            return LoopUnavailable(f"the control loop of {self.scene.id!r} failed: {st.last_error}; "
                                   "a reset starts it again from the scene's start", st, None)
        return LoopUnavailable(f"the control loop of {self.scene.id!r} is restarting ({st.last_error}){doing}; "
                               f"try again in {RETRY_AFTER:.0f} s", st, RETRY_AFTER)

    def _check(self, op: Any) -> None:
        if self._stopping and op != "stop":
            raise InputError(f"the control loop of {self.scene.id!r} was stopped")
        if self._status.state != "running":
            raise self._unavailable()

    def _send(self, rid: int, op: Any) -> None:
        self._check(op)
        try:
            with self._send_lock:
                self._conn.send((rid, op))
        except (BrokenPipeError, OSError):
            raise self._unavailable() from None

    def _ask(self, op: Any, timeout: float = ANSWER_TIMEOUT) -> dict:
        """Send one command or loop operation and wait until the child has applied it; the
        checkpoint of its answer (the state right after it)."""
        rid = next(self._ids)
        with self._lock:
            self._check(op)
            slot = self._answers[rid] = [threading.Event(), False, None]  # False: no answer (yet)
        try:
            self._send(rid, op)
            if not slot[0].wait(timeout):
                raise InputError(f"the control process of {self.scene.id!r} did not answer in {timeout} s")
        finally:
            with self._lock:
                self._answers.pop(rid, None)
        if slot[1] is False:
            raise self._unavailable(f"; {getattr(op, 'op', op)} may not have been applied")
        if slot[1] is not None:
            raise InputError(slot[1])
        return slot[2]
