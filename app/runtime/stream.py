"""Every control period's row (``app.sim.period``), from the control loop to its readers.

A ring of rows in one array: the control loop writes each period's row into the next slot
and then advances the count; each reader keeps its own position, takes the rows written
since, and learns how many it lost if it fell more than a ring behind. One writer, any
number of readers, no locks: a reader copies first and checks the count again afterwards,
so a row overwritten while it was copied is counted as lost, never returned torn.

``PeriodRing.shared`` puts the ring in shared memory, so the control process writes it and
the server's process reads it (the pipe carries commands and snapshots, not 1 kHz rows).
"""

from __future__ import annotations

from multiprocessing import shared_memory

import numpy as np

CAPACITY = 4096  # rows: 4 s of periods at 1 kHz
HEADER = 2  # float64 words: count, row size


class PeriodRing:
    """``capacity`` rows of ``size`` floats (in shared memory when built by ``shared``/``attach``)."""

    def __init__(self, size: int, capacity: int = CAPACITY, buffer=None, shm: shared_memory.SharedMemory | None = None):
        slots = capacity + 1  # one more than the readable rows: the slot being written
        words = HEADER + slots * size
        self._shm = shm
        mem = np.zeros(words) if buffer is None else np.ndarray((words,), dtype=np.float64, buffer=buffer)
        self._count = mem[0:1]  # float64 holds counts exactly up to 2**53 periods (285 000 years at 1 kHz)
        mem[1] = size
        self.rows = mem[HEADER:].reshape(slots, size)
        self.size, self.capacity, self.slots = size, capacity, slots

    @classmethod
    def shared(cls, size: int, capacity: int = CAPACITY) -> PeriodRing:
        """A new ring in shared memory (its ``name`` lets another process ``attach``)."""
        shm = shared_memory.SharedMemory(create=True, size=8 * (HEADER + (capacity + 1) * size))
        return cls(size, capacity, shm.buf, shm)

    @classmethod
    def attach(cls, name: str, size: int, capacity: int = CAPACITY) -> PeriodRing:
        """The ring ``name`` made by another process (which owns it and unlinks it)."""
        shm = shared_memory.SharedMemory(name=name)  # a child shares its parent's resource tracker
        return cls(size, capacity, shm.buf, shm)

    @property
    def name(self) -> str | None:
        return None if self._shm is None else self._shm.name

    @property
    def count(self) -> int:
        """Rows written so far."""
        return int(self._count[0])

    def slot(self) -> np.ndarray:
        """The row to write next (a view); ``commit`` makes it visible."""
        return self.rows[self.count % self.slots]

    def commit(self) -> None:
        self._count[0] += 1

    def reader(self, from_start: bool = False) -> PeriodReader:
        """A reader of the rows written from now on (or of those still in the ring)."""
        return PeriodReader(self, max(0, self.count - self.capacity) if from_start else self.count)

    def close(self, unlink: bool = False) -> None:
        if self._shm is not None:
            self.rows = self._count = None
            self._shm.close()
            if unlink:
                self._shm.unlink()
            self._shm = None


class PeriodReader:
    """One reader's position in a ring; ``take`` returns the rows written since."""

    def __init__(self, ring: PeriodRing, position: int):
        self.ring, self.position = ring, position
        self.lost = 0

    def take(self) -> np.ndarray:
        """Copies of the rows written since the last take, oldest first ((k, size), maybe k = 0).
        Rows overwritten before they could be copied are skipped and counted in ``lost``."""
        ring = self.ring
        end = ring.count
        start = max(self.position, self._oldest(end))
        self.lost += start - self.position
        idx = np.arange(start, end) % ring.slots
        rows = ring.rows[idx]  # a copy
        oldest = self._oldest(ring.count)  # rows before this may have been overwritten while copying
        if oldest > start:
            k = min(oldest - start, len(rows))
            rows, start = rows[k:], start + k
            self.lost += k
        self.position = end
        return rows

    def _oldest(self, count: int) -> int:
        """The oldest row intact while ``count`` rows are committed (the slot of row ``count``,
        which may be being written, is that of row count - slots)."""
        return count - self.ring.capacity
