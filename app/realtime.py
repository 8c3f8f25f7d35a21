"""Real time around a Session: a background control thread stepping at the scene's dt.

Inputs (master poses, clutches, parameters, toggles) go straight to the
Session, which takes its lock; the control thread steps it every dt on
absolute deadlines (no drift) and publishes an immutable JSON-ready snapshot at ~60 Hz (built in the period's
slack) that readers (the console's render loop, the API) take without waiting.
Real time is a loop around ``Session.step``, never inside it.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections import deque

from .session import Session


SWITCH_INTERVAL = 0.0002  # s: GIL hand-over period of the process while a control loop runs
RT_PRIORITY = 10
"""SCHED_FIFO priority of the control thread where the OS allows it (Linux, root or
CAP_SYS_NICE); ``VFI_TELEOP_RT_PRIORITY=0`` turns it off. With the console and 4
clients (``vfi-teleop bench --serve``, 0.15 ms steps) this thread was on time for
99.25-99.81 % of 1 ms periods with it and 94.8-96.4 % without (the GIL hand-over from the
render and viser threads); ``control_process.ControlProcess``, which runs this loop in a
process of its own and is what ``vfi-teleop serve`` uses, measured 99.78-99.91 % and
96.9-99.1 % (without priority the OS's wake-up latency on 2 busy cores remains)."""


def _raise_priority() -> bool:
    """Give the calling thread real-time priority if allowed; True when it got it."""
    prio = int(os.environ.get("VFI_TELEOP_RT_PRIORITY", RT_PRIORITY))
    if prio <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))  # 0: this thread (Linux)
    except (PermissionError, OSError):
        return False
    return True


class RealtimeSession:
    """Runs ``session`` in a daemon thread; ``snapshot`` is the latest published state."""

    def __init__(self, session: Session, snapshot_period: float = 1.0 / 60.0):
        self.session = session
        self.snapshot_period = snapshot_period
        self._snapshot = session.snapshot()
        self._stop = threading.Event()
        self._running = threading.Event()
        self._running.set()
        self._thread: threading.Thread | None = None
        self.late_periods = 0
        self.realtime_priority = False  # set by the control thread: did it get SCHED_FIFO?
        self.periods = 0
        self._step_times: deque[float] = deque(maxlen=2000)  # s, for the status line
        self._solve_times: deque[tuple[float, float]] = deque(maxlen=4000)  # (wall time, solve s)

    # ------------------------------------------------------------------ control
    def start(self) -> RealtimeSession:
        if sys.getswitchinterval() > SWITCH_INTERVAL:
            # a thread holding the GIL (render, viser's event loop) would otherwise delay the
            # control thread's wake-up by up to CPython's default 5 ms
            sys.setswitchinterval(SWITCH_INTERVAL)
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name=f"control-{self.session.scene.id}", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def pause(self) -> None:
        self._running.clear()

    def resume(self) -> None:
        self._running.set()

    @property
    def paused(self) -> bool:
        return not self._running.is_set()

    def _loop(self) -> None:
        self.realtime_priority = _raise_priority()
        dt = self.session.params.dt
        next_deadline = time.perf_counter()
        last_publish = 0.0
        while not self._stop.is_set():
            self._serve()
            if not self._running.is_set():
                self._idle()
                next_deadline = time.perf_counter()
                continue
            t0 = time.perf_counter()
            self.session.step(1)
            t1 = time.perf_counter()
            self._step_times.append(t1 - t0)
            last = self.session.last
            if last is not None:
                self._solve_times.append((t1, last.solve_time))
            if t1 - last_publish >= self.snapshot_period:
                # built here, in the period's slack: measured 94.5 % of periods on time with the
                # console and 4 clients, against 92 % when the render thread built it (GIL contention)
                self._publish()
                last_publish = t1
            self.periods += 1
            next_deadline += dt
            now = time.perf_counter()
            if now > next_deadline:
                self.late_periods += 1
                if now - next_deadline > 0.05:  # far behind (e.g. paused debugger): resynchronise
                    next_deadline = now
                continue
            time.sleep(next_deadline - now)  # releases the GIL for the render and API threads

    def _serve(self) -> None:
        """Once per period, before the step: nothing here (the control process serves its pipe)."""

    def _idle(self) -> None:
        """While paused."""
        self._running.wait(0.05)

    def _publish(self) -> None:
        self._snapshot = self.session.snapshot()

    # ------------------------------------------------------------------ reading
    def snapshot(self) -> dict:
        """The latest published state (refreshed at ~60 Hz while running, now when paused)."""
        if self._thread is None or self.paused:
            return self.session.snapshot()
        return self._snapshot

    def stats(self) -> dict:
        """Achieved control rate (Hz), median solve time over the last second (s), late periods."""
        now = time.perf_counter()
        recent = [s for t, s in list(self._solve_times) if now - t <= 1.0]
        steps = sorted(self._step_times) if self._step_times else [0.0]
        solves = sorted(recent) if recent else [0.0]
        return {
            "rate_hz": float(len(recent)),
            "solve_time_median": solves[len(solves) // 2],
            "step_time_median": steps[len(steps) // 2],
            "late_periods": self.late_periods,
            "periods": self.periods,
            "failed_solves": self.session.failed_solves,
            "paused": self.paused,
            "realtime_priority": self.realtime_priority,
        }
