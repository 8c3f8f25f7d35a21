"""Control loops in this process: a session that moves only when stepped, and one stepped in
real time by a thread of its own.

Both number the commands they apply in a journal (``inputlog``) and write every step's row
to their period ring, as the control process does: a recording reads them the same way.
"""

from __future__ import annotations

import sys
import threading

import numpy as np

from ..sim.commands import Command, Reset, Step, advance
from ..sim.methods import CommandMethods
from ..sim.session import Session
from ..sim.snapshot import Snapshot
from .inputlog import InputLog, InputLogging, Journal
from .interface import ControlStatus, LoopUnavailable
from .loop import LoopStats, RealtimeLoop
from .protocol import State, row_bytes
from .readout import LatestSnapshot, Readout
from .ring import PeriodRing

SWITCH_INTERVAL = 0.0002
"""s: GIL hand-over period of the process while a control thread runs (CPython's default,
5 ms, would let a busy render or server thread delay the control thread's wake-up)."""


class SteppedLoop(InputLogging, CommandMethods):
    """A Session that moves only when stepped (``step``): headless scripts, tests, the API's
    ``realtime: false`` sessions."""

    realtime = False

    def __init__(self, session: Session):
        self.session = session
        self.scene, self.rig = session.scene, session.rig
        self.period_layout = session.period_layout
        self.period_ring = PeriodRing(self.period_layout.size)
        self.journal = Journal()
        self._input_log: InputLog | None = None
        self._row = np.empty(self.period_layout.size)

    def stream(self, command: Command) -> None:
        """``apply``: a loop in this process answers no command, so a stream costs nothing more."""
        self.apply(command)

    def apply(self, command: Command) -> None:
        """Apply ``command`` under the session's lock, numbered in the journal (a Step makes
        its periods with their rows)."""
        if isinstance(command, Reset):
            self._end_log("the session was reset")
        s = self.session
        with s.lock:
            self.journal.add(command)
            s.commands += 1
            if isinstance(command, Step):
                for _ in range(command.n):
                    self._period()
            else:
                s.apply(command)
            self._applied(command)
            needs = None if self._input_log is None else self._input_log.needs_from()
            self.journal.trim(self.journal.count if needs is None else needs)

    def _applied(self, command: Command) -> None:
        """After a command, still under the session's lock."""

    def _period(self) -> None:
        s = self.session
        s.step(1)
        s.period_row(self.period_ring.slot())
        self.period_ring.commit()

    def step(self, n: int = 1) -> None:
        """n control periods, each one's row to the ring."""
        advance(n)  # checked first: all or nothing
        with self.session.lock:
            for _ in range(n):
                self._period()

    def state(self) -> State:
        """The session now: its checkpoint, its row, the commands applied and the ring's count."""
        s = self.session
        with s.lock:
            s.period_row(self._row)
            return State(s.checkpoint(), row_bytes(self._row), s.commands, self.period_ring.count)

    # ------------------------------------------------------------------ input log
    def _logging(self) -> bool:
        return self._input_log is not None and self._input_log.ended is None

    def start_log(self) -> State:
        """Log every command from now on (a recording); the state the log starts from."""
        with self.session.lock:
            if self._logging():
                raise RuntimeError("the input log is already being recorded")
            start = self.state()
            self._input_log = InputLog(self.journal, start)
            return start

    def _end_log(self, reason: str) -> None:
        """End the log at the rows written so far (under the lock: no step in between)."""
        with self.session.lock:
            if self._input_log is not None:
                self._input_log.end(reason, self.period_ring.count)

    # ------------------------------------------------------------------ ControlLoop
    def snapshot(self) -> Snapshot:
        return self.session.snapshot()

    def stats(self) -> LoopStats:
        return LoopStats(failed_solves=self.session.failed_solves)

    def control(self) -> ControlStatus:
        return ControlStatus()

    @property
    def paused(self) -> bool:
        return False

    def pause(self) -> None:
        """Nothing to pause: it moves only when stepped."""

    def resume(self) -> None:
        """Nothing to resume."""

    def start(self) -> SteppedLoop:
        return self

    def stop(self) -> None:
        """Nothing runs (a log being recorded ends); the period ring's signal pipe is closed."""
        self._end_log("the session's control loop stopped")
        self.period_ring.close()


class ThreadLoop(SteppedLoop):
    """The session stepped at dt by a daemon thread (``RealtimeLoop``); inputs are applied
    under the session's lock between two periods. Snapshots are read from the rows as the
    process loop's are (``readout``), in the reader's thread. If a step raises, the thread
    ends and the loop is ``failed`` until a reset, which starts a new thread."""

    realtime = True

    def __init__(self, session: Session):
        super().__init__(session)
        self._loop = self._realtime_loop()
        self._wake = threading.Event()
        self._latest = LatestSnapshot(Readout(self.scene, self.rig, self.period_layout), self.period_ring)
        self._latest.state = self.state()
        self._thread: threading.Thread | None = None

    def start(self) -> ThreadLoop:
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL))
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop.run, name=f"control-{self.scene.id}", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._end_log("the session's control loop stopped")
        self._loop.stopping.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
        self.period_ring.close()

    def apply(self, command: Command) -> None:
        status = self.control()
        if status.state == "failed" and not isinstance(command, Reset):
            raise LoopUnavailable(f"the control loop of {self.scene.id!r} failed: {status.last_error}; "
                                  "a reset starts it again from the scene's start", status, None)
        super().apply(command)
        if status.state == "failed":
            self._loop = self._realtime_loop()
            self._thread = None
            self.start()

    def _applied(self, command: Command) -> None:
        if command.op != "pose":  # the slow state changed: snapshots read it from here on
            self._latest.state = self.state()

    def _realtime_loop(self) -> RealtimeLoop:
        return RealtimeLoop(self.session, self._inbox, self.period_ring)

    def control(self) -> ControlStatus:
        if self._thread is not None and not self._thread.is_alive() and self._loop.error is not None:
            return ControlStatus("failed", 0, f"the control thread stopped: {self._loop.error}")
        return ControlStatus()

    def snapshot(self) -> Snapshot:
        if self._thread is None:
            return self.session.snapshot()
        self._latest.failure = self._loop.failure
        return self._latest.snapshot()

    def stats(self) -> LoopStats:
        return self._loop.stats()

    @property
    def paused(self) -> bool:
        return self._loop.paused

    def pause(self) -> None:
        self._loop.paused = True

    def resume(self) -> None:
        self._loop.paused = False
        self._wake.set()

    def _inbox(self, timeout: float) -> None:
        if timeout > 0.0 and self._wake.wait(timeout):
            self._wake.clear()
