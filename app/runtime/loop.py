"""The real-time loop around a Session: one step every dt on absolute deadlines.

``RealtimeLoop.run`` is the loop of both control loops (``ThreadLoop`` runs it in a thread,
``ProcessLoop`` in a process of its own). Each period it serves pending input (``inbox``),
steps the session once and writes the step's row to the period ring: nothing else. Snapshots
are built by their readers from the rows (``readout``); what the loop's owner does besides
(a checkpoint, a heartbeat) it does in ``idle``, told how much of the period is left. Real
time is a loop around ``Session.step``, never inside it. Where the OS allows it (Linux, root
or CAP_SYS_NICE) the loop's thread runs at SCHED_FIFO priority ``RT_PRIORITY``;
``VFI_TELEOP_RT_PRIORITY=0`` turns that off.

The loop's timing is kept as samples (``Timing``: the end, step time and solve time of the
last ``SAMPLES`` periods), cheap to record; ``stats_of`` makes the statistics of them where
they are read.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from ..sim.session import Session
from .protocol import Timing
from .ring import PeriodRing

RT_PRIORITY = 10
FAR_BEHIND = 0.05  # s: a loop this late (e.g. a paused debugger) resynchronises instead of catching up
SAMPLES = 2048  # periods of timing kept (2 s at 1 kHz)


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


def _median(values: np.ndarray) -> float:
    return float(np.sort(values)[len(values) // 2]) if len(values) else 0.0


def stats_of(timing: Timing, now: float, failed_solves: int) -> LoopStats:
    """The statistics of ``timing`` at perf_counter time ``now``: the rate is the periods that
    ended in the last second, the solve median theirs, the step median that of all samples."""
    ends = np.frombuffer(timing.ends)
    recent = ends > now - 1.0
    solves = np.frombuffer(timing.solve_times)[recent]
    return LoopStats(float(np.count_nonzero(recent)), _median(solves), _median(np.frombuffer(timing.step_times)),
                     timing.late_periods, timing.periods, failed_solves, timing.paused, timing.realtime_priority)


class RealtimeLoop:
    """Steps ``session`` every dt until ``stop``, each step's row to ``ring``; see the module
    docstring.

    inbox(timeout): serve pending input, waiting for some at most ``timeout`` s (called once
    per period with 0, and repeatedly while paused). idle(left): called after each period's
    row (and while paused) with the seconds left until the next deadline (< 0: late). ``priority``: the
    SCHED_FIFO priority to ask for (None: ``priority_wanted()``). An exception of a step ends
    ``run``; ``error`` then says what it was.
    """

    def __init__(self, session: Session, inbox: Callable[[float], None], ring: PeriodRing,
                 idle: Callable[[float], None] | None = None, priority: int | None = None):
        self.session, self.ring = session, ring
        self.inbox, self.idle = inbox, idle
        self.priority = priority
        self.error: str | None = None
        self.stopping = threading.Event()
        self.paused = False
        self.periods = 0
        self.late_periods = 0
        self.realtime_priority = False
        self.failure: str | None = None  # the status of the last failed solve
        self._samples = np.zeros((3, SAMPLES))  # end (perf_counter s), step time, solve time per period
        self._samples[0] = -np.inf

    def run(self) -> None:
        try:
            self._run()
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            raise

    def period(self) -> None:
        """One step and its row (also what a Step command does, once per step)."""
        t0 = time.perf_counter()
        s = self.session
        with s.lock:  # a step and its row together
            s.step(1)
            s.period_row(self.ring.slot())
            self.ring.commit()
        t1 = time.perf_counter()
        i = self.periods % SAMPLES
        self._samples[:, i] = (t1, t1 - t0, s.solve_time)
        if not s.solved:
            self.failure = s.last.status
        self.periods += 1

    def _run(self) -> None:
        self.realtime_priority = raise_priority(priority_wanted() if self.priority is None else self.priority)
        dt = self.session.params.dt
        deadline = time.perf_counter()
        idle = self.idle or (lambda left: None)
        while not self.stopping.is_set():
            self.inbox(0.0)
            if self.paused:
                idle(0.005)
                self.inbox(0.005)
                deadline = time.perf_counter()
                continue
            self.period()
            deadline += dt
            now = time.perf_counter()
            if now > deadline:
                self.late_periods += 1
                if now - deadline > FAR_BEHIND:
                    deadline = now
            idle(deadline - now)  # < 0 when late: only what cannot wait
            now = time.perf_counter()
            if now < deadline:
                time.sleep(deadline - now)  # releases the GIL for the other threads

    def timing(self) -> Timing:
        """The timing samples, oldest first, and the counters."""
        n = min(self.periods, SAMPLES)
        order = (np.arange(self.periods - n, self.periods) % SAMPLES)
        ends, steps, solves = self._samples[:, order]
        return Timing(self.periods, self.late_periods, self.paused, self.realtime_priority, ends.tobytes(),
                      steps.tobytes(), solves.tobytes(), self.failure)

    def stats(self) -> LoopStats:
        return stats_of(self.timing(), time.perf_counter(), self.session.failed_solves)
