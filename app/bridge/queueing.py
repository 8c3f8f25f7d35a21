"""The bridge's bounded queue of move and state commands (the dVRK's contract: servo commands depth
one, move and state commands queued, bounded).

A servo command replaces the one waiting (the transport keeps one message per servo topic: its
subscription depth is 1, ``contract``). A move or state command waits here, in the order received,
for the one worker thread that hands it to the control loop and waits until it is applied (so a
refusal is said on ``error``); the transport's thread never waits. When DEPTH commands are
already waiting, a new one is dropped and ``full`` says so: nothing changes.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable

DEPTH = 16
"""Move and state commands that may wait (the control loop applies one per period: 16 ms at 1 kHz)."""


class CommandQueue:
    """A bounded FIFO of callables run by one worker thread (module docstring)."""

    def __init__(self, full: Callable[[str], None], depth: int = DEPTH):
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._full, self.depth = full, depth
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, name="bridge-commands", daemon=True)
        self._thread.start()

    def put(self, topic: str, run: Callable[[], None]) -> bool:
        """Queue ``run``; False (and ``full`` told which topic) when DEPTH are waiting."""
        try:
            self._q.put_nowait(run)
            return True
        except queue.Full:
            self._full(f"{topic}: refused: {self.depth} move and state commands are already waiting; allowed: "
                       "one more once the control loop has applied the next (nothing changed)")
            return False

    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                run = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                run()
            finally:
                self._q.task_done()

    def join(self) -> None:
        """Until every queued command has run."""
        self._q.join()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
