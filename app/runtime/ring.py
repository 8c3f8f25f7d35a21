"""Every control period's row (``app.sim.period``), from the control loop to its readers.

A ring of rows in one array: the control loop writes each period's row into the next slot
and then advances the count; each reader keeps its own position, takes the rows written
since, and learns how many it lost if it fell more than a ring behind. One writer, any
number of readers, no locks: a reader copies first and checks the count again afterwards,
so a row overwritten while it was copied is counted as lost, never returned torn.

``PeriodRing.shared`` puts the ring in shared memory, so the control process writes it and
the server's process reads it (the pipe carries commands, not 1 kHz rows). The loop writes
every period's row, read or not: the rows are the loop's output (snapshots are built from
them, a restart re-simulates up to the last of them). Readers live in the process that made
the ring.

A reader that must answer as soon as a row is there (a device stream: the force goes back
within the period) waits on ``signal_fd`` instead of polling: while the ring has a ``waiter``,
every commit writes one byte to a pipe (non-blocking: a full pipe is skipped, never waited
for), so the reader's event loop wakes when the row is committed. The ring of a control
process gets the pipe's write end in the child (``attach(..., signal=fd)``).
"""

from __future__ import annotations

import os
import threading
from multiprocessing import shared_memory

import numpy as np

CAPACITY = 4096  # rows: 4 s of periods at 1 kHz
HEADER = 4  # float64 words: count, row size, readers, waiters


def signal_pipe() -> tuple[int, int]:
    """A pipe (read fd, write fd), both ends non-blocking."""
    r, w = os.pipe()
    os.set_blocking(r, False)
    os.set_blocking(w, False)
    return r, w


class PeriodRing:
    """``capacity`` rows of ``size`` floats (in shared memory when built by ``shared``/``attach``).
    ``signal``: (read fd, write fd) of the commit signal; None: a pipe of its own (in-process);
    either end may be None where it is not used (the write end lives in the control process)."""

    def __init__(self, size: int, capacity: int = CAPACITY, buffer=None, shm: shared_memory.SharedMemory | None = None,
                 signal: tuple[int | None, int | None] | None = None):
        slots = capacity + 1  # one more than the readable rows: the slot being written
        words = HEADER + slots * size
        self._shm = shm
        mem = np.zeros(words) if buffer is None else np.ndarray((words,), dtype=np.float64, buffer=buffer)
        self._count = mem[0:1]  # float64 holds counts exactly up to 2**53 periods (285 000 years at 1 kHz)
        mem[1] = size
        self._readers = mem[2:3]
        self._waiters = mem[3:4]
        self._own_signal = signal is None
        self.signal_fd, self._signal_w = signal_pipe() if signal is None else signal
        self._lock = threading.Lock()  # readers come and go in several threads of one process
        self.rows = mem[HEADER:].reshape(slots, size)
        self.size, self.capacity, self.slots = size, capacity, slots

    @classmethod
    def shared(cls, size: int, capacity: int = CAPACITY, signal_fd: int | None = None) -> PeriodRing:
        """A new ring in shared memory (its ``name`` lets another process ``attach``), read here,
        its commits signalled on ``signal_fd`` by the process that writes it."""
        shm = shared_memory.SharedMemory(create=True, size=8 * (HEADER + (capacity + 1) * size))
        return cls(size, capacity, shm.buf, shm, (signal_fd, None))

    @classmethod
    def attach(cls, name: str, size: int, capacity: int = CAPACITY, signal: int | None = None) -> PeriodRing:
        """The ring ``name`` made by another process (which owns it and unlinks it), written
        here; ``signal``: the write end of its commit signal."""
        shm = shared_memory.SharedMemory(name=name)  # a child shares its parent's resource tracker
        return cls(size, capacity, shm.buf, shm, (None, signal))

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
        if self._waiters[0] > 0.0 and self._signal_w is not None:
            try:
                os.write(self._signal_w, b"\1")
            except (BlockingIOError, OSError):  # a full pipe: the waiter is behind and will take all rows
                pass

    def wait(self) -> None:
        """Signal commits on ``signal_fd`` from now on (until ``unwait``): for a reader that
        waits on that fd (and drains it) rather than polling."""
        with self._lock:
            self._waiters[0] += 1.0

    def unwait(self) -> None:
        with self._lock:
            self._waiters[0] = max(0.0, self._waiters[0] - 1.0)

    def reader(self, from_start: bool = False, at: int | None = None) -> PeriodReader:
        """A reader of the rows written from now on (or of those still in the ring, or from
        ring position ``at``); close it when done."""
        with self._lock:
            self._readers[0] += 1.0
        start = at if at is not None else max(0, self.count - self.capacity) if from_start else self.count
        return PeriodReader(self, start)

    def latest(self, k: int = 1) -> np.ndarray:
        """Copies of the last ``k`` rows committed ((k, size), oldest first; fewer if fewer
        were written). The slot being written is never among them."""
        end = self.count
        idx = np.arange(max(0, end - k), end) % self.slots
        return self.rows[idx]

    def _drop_reader(self) -> None:
        with self._lock:
            self._readers[0] = max(0.0, self._readers[0] - 1.0)

    def close(self, unlink: bool = False) -> None:
        if self._own_signal and self.signal_fd is not None:
            os.close(self.signal_fd)
            os.close(self._signal_w)
            self.signal_fd = self._signal_w = None
        if self._shm is not None:
            self.rows = self._count = self._readers = self._waiters = None
            self._shm.close()
            if unlink:
                self._shm.unlink()
            self._shm = None


class PeriodReader:
    """One reader's position in a ring; ``take`` returns the rows written since."""

    def __init__(self, ring: PeriodRing, position: int):
        self.ring, self.position = ring, position
        self.lost = 0
        self.closed = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.ring._drop_reader()

    def __enter__(self) -> PeriodReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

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
