"""The real-time loop around a Session: one step every dt on absolute deadlines.

``RealtimeLoop.run`` is the loop of both control loops (``ThreadLoop`` runs it in a thread,
``ProcessLoop`` in a process of its own). Each period it serves pending input (``inbox``),
steps the session once, and every ``snapshot_period`` publishes a snapshot, built in the
slack of two periods: the state after one step, then its constraint states from the next
step's QP, which measured them at that state (``Session.deferred_snapshot``). Real time is
a loop around ``Session.step``, never inside it. Where the OS allows it (Linux, root or CAP_SYS_NICE) the loop's thread runs at SCHED_FIFO priority
``RT_PRIORITY``; ``VFI_TELEOP_RT_PRIORITY=0`` turns that off.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass

from ..sim.session import Session
from ..sim.snapshot import Snapshot
from .stream import PeriodRing

RT_PRIORITY = 10
FAR_BEHIND = 0.05  # s: a loop this late (e.g. a paused debugger) resynchronises instead of catching up


@dataclass(frozen=True)
class LoopStats:
    """How the control loop keeps time: achieved rate (Hz, steps in the last second), median
    solve and step times (s), periods late and in all, failed solves, paused, real-time priority."""

    rate_hz: float = 0.0
    solve_time_median: float = 0.0
    step_time_median: float = 0.0
    late_periods: int = 0
    periods: int = 0
    failed_solves: int = 0
    paused: bool = False
    realtime_priority: bool = False

    def to_json(self) -> dict:
        return asdict(self)


def priority_wanted() -> int:
    """The SCHED_FIFO priority control loops ask for (``VFI_TELEOP_RT_PRIORITY``; 0: none)."""
    return int(os.environ.get("VFI_TELEOP_RT_PRIORITY", RT_PRIORITY))


def raise_priority(prio: int) -> bool:
    """Give the calling thread real-time priority ``prio`` if allowed; True when it got it."""
    if prio <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))  # 0: this thread (Linux)
    except (PermissionError, OSError):
        return False
    return True


def drop_priority() -> None:
    """The calling thread back to the normal scheduling policy (after ``raise_priority``)."""
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


def _median(values) -> float:
    s = sorted(values)
    return s[len(s) // 2] if s else 0.0


class RealtimeLoop:
    """Steps ``session`` every dt until ``stop``; see the module docstring.

    inbox(timeout): serve pending input, waiting for some at most ``timeout`` s (called once
    per period with 0, and repeatedly while paused); publish(snapshot): hand a snapshot to
    the readers. ``priority``: the SCHED_FIFO priority to ask for (None: ``priority_wanted()``).
    ``ring``: a PeriodRing that gets every period's row while it has readers (``stream``).
    An exception of a step ends ``run``; ``error`` then says what it was.
    """

    def __init__(self, session: Session, inbox: Callable[[float], None], publish: Callable[[Snapshot], None],
                 snapshot_period: float = 1.0 / 60.0, priority: int | None = None, ring: PeriodRing | None = None):
        self.session = session
        self.ring = ring
        self.priority = priority
        self.error: str | None = None
        self.inbox, self.publish = inbox, publish
        self.snapshot_period = snapshot_period
        self.stopping = threading.Event()
        self.paused = False
        self.periods = 0
        self.late_periods = 0
        self.realtime_priority = False
        self._step_times: deque[float] = deque(maxlen=2000)  # s
        self._solve_times: deque[tuple[float, float]] = deque(maxlen=4000)  # (wall time, solve s)

    def run(self) -> None:
        try:
            self._run()
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            raise

    def _run(self) -> None:
        self.realtime_priority = raise_priority(priority_wanted() if self.priority is None else self.priority)
        dt = self.session.params.dt
        deadline = time.perf_counter()
        last_publish = -1e9
        deferred = None
        while not self.stopping.is_set():
            self.inbox(0.0)
            if self.paused:
                self.inbox(0.005)
                deadline = time.perf_counter()
                continue
            t0 = time.perf_counter()
            with self.session.lock:  # a step and its row together (an input log's steps have their rows)
                self.session.step(1)
                if self.ring is not None and self.ring.wanted:
                    self.session.period_row(self.ring.slot())
                    self.ring.commit()
            t1 = time.perf_counter()
            self._step_times.append(t1 - t0)
            self._solve_times.append((t1, self.session.solve_time))
            if deferred is not None:  # its constraint states are this step's (a snapshot costs two periods)
                self.publish(self.session.complete_snapshot(deferred))
                deferred = None
            elif t1 - last_publish >= self.snapshot_period:
                deferred = self.session.deferred_snapshot()
                last_publish = t1
            self.periods += 1
            deadline += dt
            now = time.perf_counter()
            if now > deadline:
                self.late_periods += 1
                if now - deadline > FAR_BEHIND:
                    deadline = now
                continue
            time.sleep(deadline - now)  # releases the GIL for the other threads

    def stats(self) -> LoopStats:
        now = time.perf_counter()
        recent = [s for t, s in list(self._solve_times) if now - t <= 1.0]
        return LoopStats(float(len(recent)), _median(recent), _median(list(self._step_times)), self.late_periods,
                         self.periods, self.session.failed_solves, self.paused, self.realtime_priority)
