"""Control loops in this process: a session that moves only when stepped, and one stepped in
real time by a thread of its own."""

from __future__ import annotations

import sys
import threading

from ..sim.commands import Command, Reset, SetMasterPose, step
from ..sim.methods import CommandMethods
from ..sim.session import Session
from ..sim.snapshot import Snapshot
from .client import ControlStatus, LoopUnavailable
from .inputlog import LogTake, SessionLog
from .loop import LoopStats, RealtimeLoop
from .stream import PeriodRing

SWITCH_INTERVAL = 0.0002
"""s: GIL hand-over period of the process while a control thread runs (CPython's default,
5 ms, would let a busy render or server thread delay the control thread's wake-up)."""


class SteppedLoop(CommandMethods):
    """A Session that moves only when stepped (``step``): headless scripts, tests, the API's
    ``realtime: false`` sessions."""

    realtime = False

    def __init__(self, session: Session):
        self.session = session
        self.scene, self.rig = session.scene, session.rig
        self.period_layout = session.period_layout
        self.period_ring = PeriodRing(self.period_layout.size)
        self._input_log = SessionLog(session, self.period_ring)

    def apply(self, command: Command) -> None:
        self._before(command)
        self.session.apply(command)

    def stream(self, command: Command) -> None:
        """Apply a streamed command (a script's servo_cp at hundreds a second) without
        publishing a snapshot for it; it raises as ``apply`` does."""
        self._before(command)
        self.session.apply(command)

    def _before(self, command: Command) -> None:
        if isinstance(command, Reset):
            self._input_log.end("the session was reset")

    def start_log(self) -> dict:
        """Log every command from now on (a recording); the checkpoint the log starts from."""
        return self._input_log.start()

    def take_log(self) -> LogTake:
        return self._input_log.take()

    def stop_log(self) -> LogTake:
        return self._input_log.stop()

    def step(self, n: int = 1) -> None:
        """n control periods (each one's row to the ring while it has readers)."""
        if not self.period_ring.wanted:
            self.session.step(n)
            return
        step(n)  # checked first: all or nothing
        with self.session.lock:
            for _ in range(n):
                self.session.step(1)
                self.session.period_row(self.period_ring.slot())
                self.period_ring.commit()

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
        self._input_log.end("the session's control loop stopped")
        self.period_ring.close()


class ThreadLoop(SteppedLoop):
    """The session stepped at dt by a daemon thread (``RealtimeLoop``); inputs are applied
    under the session's lock between two periods. If a step raises, the thread ends and the
    loop is ``failed`` until a reset, which starts a new thread."""

    realtime = True

    def __init__(self, session: Session, snapshot_period: float = 1.0 / 60.0):
        super().__init__(session)
        self.snapshot_period = snapshot_period
        self._loop = self._realtime_loop()
        self._wake = threading.Event()
        self._snapshot = session.snapshot()
        self._thread: threading.Thread | None = None

    def start(self) -> ThreadLoop:
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL))
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop.run, name=f"control-{self.scene.id}", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._input_log.end("the session's control loop stopped")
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
        self._before(command)
        self.session.apply(command)
        if not isinstance(command, SetMasterPose):
            self._publish(self.session.snapshot())
        if status.state == "failed":
            self._loop = self._realtime_loop()
            self._thread = None
            self.start()

    def _realtime_loop(self) -> RealtimeLoop:
        return RealtimeLoop(self.session, self._inbox, self._publish, self.snapshot_period, ring=self.period_ring)

    def control(self) -> ControlStatus:
        if self._thread is not None and not self._thread.is_alive() and self._loop.error is not None:
            return ControlStatus("failed", 0, f"the control thread stopped: {self._loop.error}")
        return ControlStatus()

    def snapshot(self) -> Snapshot:
        return self._snapshot if self._thread is not None else self.session.snapshot()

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

    def _publish(self, snapshot: Snapshot) -> None:
        self._snapshot = snapshot
