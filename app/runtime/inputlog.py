"""The input log of a control loop while it is recorded: which commands, up to which step.

A recording holds the period rows of steps s0+1 .. s_end and the commands that made them
(``Session.start_log``: the checkpoint at step s0, then every command and step). Rows reach
the recorder through the period ring and commands through the loop, so the recorder needs
to know how far the commands it has cover the rows: ``LogTake.confirmed`` is the step up
to which every command has been handed over. A row of a later step may still change: a
supervised control process that dies restarts from its last checkpoint (``confirmed``) and
makes the steps after it again, and the rows the dead one made after it are not part of the
history (nor are the commands it applied after it, which never reached the parent).

The log ends when the recording stops, when the session is reset (a recording is of one run
from one start) and when the loop stops; ``ended`` says why, and ``ring_end`` is the ring's
count at that moment: rows written after it (of the reset session) are not part of it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from ..sim.session import Session


@dataclass
class LogTake:
    """Commands handed over since the last take (``Session.start_log``'s event dicts), the
    step they cover, and, once the log has ended, why and the ring count it ended at."""

    events: list[dict] = field(default_factory=list)
    confirmed: int = 0
    ended: str | None = None
    ring_end: int | None = None


class InputLog:
    """The commands of a loop's log as they arrive (from another thread or process)."""

    def __init__(self, start_step: int):
        self._lock = threading.Lock()
        self._events: list[dict] = []
        self._confirmed = start_step
        self.ended: str | None = None
        self._ring_end: int | None = None

    def add(self, events: list[dict], steps: int) -> None:
        """Commands through step ``steps`` (ignored once the log has ended)."""
        with self._lock:
            if self.ended is None:
                self._events += events
                self._confirmed = steps

    def end(self, reason: str, ring_count: int) -> None:
        with self._lock:
            if self.ended is None:
                self.ended, self._ring_end = reason, ring_count

    def take(self) -> LogTake:
        with self._lock:
            out, self._events = self._events, []
            return LogTake(out, self._confirmed, self.ended, self._ring_end)


class SessionLog:
    """The log of a Session in this process (``SteppedLoop``, ``ThreadLoop``): its period rows
    are written under the session's lock, so every step logged has its row in the ring."""

    def __init__(self, session: Session, ring):
        self.session, self.ring = session, ring
        self.log: InputLog | None = None

    def start(self) -> dict:
        with self.session.lock:
            if self.log is not None and self.log.ended is None:
                raise RuntimeError("the input log is already being recorded")
            start = self.session.start_log()
            self.log = InputLog(start["steps"])
            return start

    def take(self) -> LogTake:
        if self.log is None:
            raise RuntimeError("no input log was started")
        with self.session.lock:
            if self.log.ended is None:
                self.log.add(self.session.take_log() or [], self.session.steps)
        return self.log.take()

    def end(self, reason: str) -> None:
        """End the log now (before a reset, or when the loop stops)."""
        with self.session.lock:
            if self.log is not None and self.log.ended is None:
                self.log.add(self.session.stop_log() or [], self.session.steps)
                self.log.end(reason, self.ring.count)

    def stop(self) -> LogTake:
        self.end("the recording was stopped")
        return self.take()
