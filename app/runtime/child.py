"""The control process's side of ``process.ProcessLoop``: a RealtimeLoop whose inbox is the
pipe to the parent (the messages are listed in ``process``)."""

from __future__ import annotations

import dataclasses
import signal
import time
from collections.abc import Sequence
from typing import Any

from ..sim.commands import Command
from ..sim.scene import parse_scene
from ..sim.session import Session
from ..sim.snapshot import Snapshot
from .loop import LoopStats, RealtimeLoop
from .stream import PeriodRing

STATS_PERIOD = 0.5  # s: how often the child recomputes its timing statistics
BEAT_PERIOD = 0.25  # s: the longest the child stays silent


class ChildLoop:
    """The child's side: a RealtimeLoop whose inbox is the pipe."""

    def __init__(self, session: Session, conn, snapshot_period: float, paused: bool, priority: int,
                 ring: PeriodRing | None = None):
        self.session, self.conn = session, conn
        self.loop = RealtimeLoop(session, self.inbox, self.publish, snapshot_period, priority, ring)
        self.loop.paused = paused
        self._outbox: Snapshot | None = None
        self._stats: tuple[float, LoopStats] = (-1e9, LoopStats())
        self._sent = time.perf_counter()
        self._stopped_log: list[dict] | None = None  # the end of a log stopped by "stop_log", to send
        self._send(("state", session.snapshot(), self.stats(), session.checkpoint(), self._log_out()))  # ready

    def publish(self, snapshot: Snapshot) -> None:
        self._outbox = snapshot

    def stats(self) -> LoopStats:
        t, cached = self._stats
        now = time.perf_counter()
        if now - t > STATS_PERIOD:
            cached = self.loop.stats()
            self._stats = (now, cached)
        lp = self.loop
        return dataclasses.replace(cached, late_periods=lp.late_periods, periods=lp.periods,
                                   failed_solves=self.session.failed_solves, paused=lp.paused,
                                   realtime_priority=lp.realtime_priority)

    def _send(self, msg: tuple) -> None:
        self.conn.send(msg)
        self._sent = time.perf_counter()

    def inbox(self, timeout: float) -> None:
        if self._outbox is not None:  # the checkpoint: the state of the step that completed the snapshot
            self._send(("state", self._outbox, self.stats(), self.session.checkpoint(), self._log_out()))
            self._outbox = None
        elif time.perf_counter() - self._sent > BEAT_PERIOD:
            self._send(("beat", self.stats()))
        if not self.conn.poll(timeout):
            return
        while self.conn.poll():
            rid, op = self.conn.recv()
            error = self._do(op)
            if rid:
                s = self.session
                self._send(("answer", rid, error, s.snapshot(), self.stats(), s.checkpoint(), self._log_out()))
            elif error is not None:
                self._send(("error", error))

    def _log_out(self) -> list[dict] | None:
        """The commands logged since the last message (None: not logging), sent with each
        state and answer, whose checkpoint is the step they reach."""
        out, self._stopped_log = self._stopped_log, None
        more = self.session.take_log()
        return out if more is None else (out or []) + more

    def _do(self, op: Any) -> str | None:
        try:
            if op == "pause":
                self.loop.paused = True
            elif op == "resume":
                self.loop.paused = False
            elif op == "stop":
                self.loop.stopping.set()
            elif op == "start_log":
                self.session.start_log()
            elif op == "stop_log":
                self._stopped_log = self.session.stop_log() or []
            else:
                self.session.apply(op)
        except Exception as exc:  # noqa: BLE001 - say what failed, keep the loop running
            return f"{getattr(op, 'op', op)} failed: {type(exc).__name__}: {exc}"
        return None


def child_main(conn, scene: dict, initial: Sequence[Command], snapshot_period: float,
               checkpoint: dict | None, paused: bool, priority: int, ring: tuple[str, int, int] | None = None,
               log: bool = False, ring_signal=None) -> None:
    """The child process: the session (restored from ``checkpoint`` if given, then the
    commands ``initial``, logged when ``log``: a recording goes on), stepped in real time,
    writing its period rows to the parent's ring ``ring`` (name, row size, capacity) and
    signalling them on ``ring_signal`` (the write end of the ring's commit pipe, a Connection). Ctrl-C in a terminal reaches the whole process
    group; the parent stops the child (or the child ends when the pipe closes), so the child
    ignores it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        session = Session(parse_scene(scene, "control process"))
        if checkpoint is not None:
            session.restore(checkpoint)
        if log:
            session.start_log()
        for c in initial:
            session.apply(c)
        rows = None if ring is None else PeriodRing.attach(*ring, signal=None if ring_signal is None else ring_signal.fileno())
        ChildLoop(session, conn, snapshot_period, paused, priority, rows).loop.run()
    except (BrokenPipeError, EOFError, ConnectionError):  # the parent went away
        pass
    except Exception as exc:
        try:
            conn.send(("crash", f"{type(exc).__name__}: {exc}"))
        finally:
            raise SystemExit(1) from None
