"""A recording played back on a timeline, behind the ``ControlLoop`` interface a console draws.

``ReplayLoop`` holds a ``RecordedRun`` and a clock: while playing, the time advances at
``speed`` times the wall clock (0.25x to 4x) and stops at the end; ``seek`` jumps anywhere.
``snapshot()`` is the recorded instant at the current time, so the console draws the robots,
forces and constraint colours as they were; ``latest_image()`` is the endoscope's recorded
JPEG at that time (None without images). Nothing can be commanded: ``apply`` raises.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from ..runtime.interface import ControlStatus
from ..runtime.loop import LoopStats
from ..runtime.ring import PeriodRing
from ..sim.commands import Command
from ..sim.errors import InputError
from ..sim.methods import CommandMethods
from ..sim.snapshot import Snapshot
from .replay import RecordedRun

SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)


class ReplayLoop(CommandMethods):
    """See the module docstring; ``time`` is the session's time (s), from ``start`` to ``end``."""

    realtime = True

    def __init__(self, run: RecordedRun, name: str = "recording"):
        self.run, self.name = run, name
        self.scene, self.rig, self.period_layout = run.scene, run.rig, run.layout
        self.period_ring = PeriodRing(run.layout.size, capacity=1)  # never written: a replay makes no periods
        self.start_time = float(run.times[0])
        self.end_time = float(run.times[-1])
        self._lock = threading.Lock()
        self._t, self._wall, self._playing, self._speed = self.start_time, time.monotonic(), False, 1.0
        self._cache: tuple[int, Snapshot] | None = None

    @classmethod
    def open(cls, path) -> ReplayLoop:
        return cls(RecordedRun(path), Path(path).name)

    # ------------------------------------------------------------------ the timeline
    @property
    def time(self) -> float:
        with self._lock:
            return self._now()

    def _now(self) -> float:
        if not self._playing:
            return self._t
        t = self._t + (time.monotonic() - self._wall) * self._speed
        if t >= self.end_time:
            self._t, self._playing = self.end_time, False
            return self.end_time
        return t

    @property
    def speed(self) -> float:
        return self._speed

    @property
    def playing(self) -> bool:
        with self._lock:
            self._now()
            return self._playing

    def seek(self, t: float) -> None:
        """Jump to time ``t`` (clamped to the recording)."""
        with self._lock:
            self._t, self._wall = min(max(float(t), self.start_time), self.end_time), time.monotonic()

    def play(self) -> None:
        with self._lock:
            if self._now() >= self.end_time:
                self._t = self.start_time
            self._wall, self._playing = time.monotonic(), True

    def set_speed(self, speed: float) -> None:
        if speed not in SPEEDS:
            raise InputError(f"speed: must be one of {', '.join(f'{s:g}x' for s in SPEEDS)}, got {speed!r}")
        with self._lock:
            self._t, self._wall, self._speed = self._now(), time.monotonic(), speed

    def history(self, t0: float, t1: float, hz: float) -> list[Snapshot]:
        """Recorded instants from ``t0`` to ``t1`` at about ``hz`` (for plots that follow a seek)."""
        i0, i1 = self.run.index_at(t0), self.run.index_at(t1)
        step = max(1, int(round((i1 - i0) / max(1.0, (t1 - t0) * hz))))
        return [self.run.snapshot(i) for i in range(i0, i1 + 1, step)]

    # ------------------------------------------------------------------ ControlLoop
    def snapshot(self) -> Snapshot:
        i = self.run.index_at(self.time)
        cached = self._cache
        if cached is None or cached[0] != i:
            cached = self._cache = (i, self.run.snapshot(i))
        return cached[1]

    def latest_image(self, eye: int = 0) -> bytes | None:
        """The recorded endoscope JPEG of ``eye`` (0: left) at the current time (None: the recording has none)."""
        return self.run.image_at(self.time, eye)

    def apply(self, command: Command) -> None:
        raise InputError("a replay shows a recording and cannot be commanded")

    stream = apply

    def stats(self) -> LoopStats:
        return LoopStats(paused=not self.playing)

    def control(self) -> ControlStatus:
        return ControlStatus()

    @property
    def paused(self) -> bool:
        return not self.playing

    def pause(self) -> None:
        with self._lock:
            self._t, self._playing = self._now(), False

    def resume(self) -> None:
        self.play()

    def start(self) -> ReplayLoop:
        return self

    def stop(self) -> None:
        self.pause()

    def start_log(self) -> dict:
        raise InputError("a replay cannot be recorded")

    def take_log(self):
        raise InputError("a replay cannot be recorded")

    def stop_log(self):
        raise InputError("a replay cannot be recorded")
