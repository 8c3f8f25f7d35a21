"""Recording a control loop's periods to MCAP, in a thread of the server, off the control loop.

The control loop (thread or process) writes every period's row to its period ring; a thread
of its own copies new rows out of the ring every ``POLL`` s (so a flush that waits seconds
for the disk cannot let the ring overrun), and the recorder's thread makes the input log of
them (``inputlog.EventLog``: each row's command count says which of the loop's journaled
commands came before its step) and writes them (``mcap_writer``), subsampled to ``rate_hz``
by step, deterministically. The rows and the log are made of the same rows, so the log
covers exactly the rows written, whatever the machine's load: a restarted control process
continues the ring's steps, and a recorder that falls behind writes late, never wrongly.
The file is flushed every ``FLUSH_PERIOD`` s, so it is a complete MCAP up to then.

It stops when asked, when the loop's log ends (a reset, the loop stopped), when the loop has
failed, at the per-recording cap (``max_bytes``), when ``room()`` says there is no room (the
store's total cap, a disk near full), when the disk refuses a write, or when rows were lost
(the recorder more than a ring behind: the rows after the gap could not be logged exactly);
``reason`` says which. A stop asked for writes the rows taken so far for at most
``STOP_BUDGET`` s (a loaded machine may have left a backlog to encode; the rest is not
recorded, and the end metadata counts it in ``rows_lost``), then closes the file with its
input log: the stop returns with the file complete.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..runtime.client import ControlLoop
from ..runtime.inputlog import LogTake
from .channels import ChannelSet, keep_step
from .events import EventLog, input_log
from .writer import (
    DiskFull,
    RecordingWriter,
    end_metadata,
    iso,
    start_metadata,
)

log = logging.getLogger("vfi_teleop.recorder")

POLL = 0.05  # s between two takes of the ring (50 rows at 1 kHz; the ring holds 4 s)
FLUSH_PERIOD = 0.5  # s: the file is complete on disk at least this often
STOP_BUDGET = 0.5  # s: how long a stop asked for may spend writing the rows taken before it
BLOCK = 200  # rows encoded at once


class Recorder:
    """Records ``loop`` to ``path``; ``start`` it, ``stop`` it, read ``state``, ``reason`` and
    ``info``. ``metadata``: what the caller knows (scene file, overrides, ids); ``on_end``
    is called once the file is closed."""

    def __init__(self, loop: ControlLoop, path: str | Path, metadata: dict, rate_hz: float | None = None,
                 max_bytes: int | None = None, room: Callable[[], str | None] | None = None,
                 on_end: Callable[[Recorder], None] | None = None):
        self.loop, self.path, self.rate_hz = loop, Path(path), rate_hz
        self.max_bytes, self.room, self.on_end = max_bytes, room, on_end
        self.metadata = dict(metadata)
        self.layout = loop.period_layout
        self.dt = loop.scene.controller.dt
        self.state = "recording"  # then "stopped" (see reason) or "failed" (the file could not be finished)
        self.reason: str | None = None
        self.started = time.time()
        self.ended: float | None = None
        self._stop = threading.Event()
        self._stop_reason = "the recording was stopped"
        self._thread: threading.Thread | None = None
        self._stop_asked: float | None = None  # monotonic time of the stop asked for
        self._drained: list[tuple[int, np.ndarray]] = []  # (ring position of the first, rows) not yet taken
        self._drain_lock = threading.Lock()
        self._done = threading.Event()
        self._backlog = np.empty((0, self.layout.size))  # rows taken, not yet logged and written
        self._next = 0  # ring position of the next row the recording needs
        self._gap = False  # rows were lost: the recording ends before them
        self.rows_lost = 0
        self.cpu_seconds: float | None = None

    # ------------------------------------------------------------------ control
    def start(self) -> Recorder:
        """Open the file and start logging and taking rows (raises, with nothing left open, if it cannot)."""
        start = self.loop.start_log()
        self.start_checkpoint = start.checkpoint
        self.reader = self.loop.period_ring.reader(at=start.ring_count)
        self._next = start.ring_count
        self.events = EventLog(self.layout, start)
        self.start_step = self.written_step = start.steps
        self.start_time = float(self.start_checkpoint["t"])
        try:
            channels = ChannelSet.for_robots(self.layout, self.loop.rig.robots, self.loop.scene)
            self.writer = RecordingWriter(self.path, channels, self._start_metadata())
        except BaseException:
            self.loop.stop_log()
            self.reader.close()
            raise
        self._thread = threading.Thread(target=self._run, name=f"recorder-{self.path.stem}", daemon=True)
        self._drainer = threading.Thread(target=self._drain_run, name=f"recorder-ring-{self.path.stem}", daemon=True)
        self._thread.start()
        self._drainer.start()
        return self

    def stop(self, reason: str = "the recording was stopped", timeout: float = 10.0) -> None:
        """Stop and close the file (returns once it is closed, or after ``timeout`` s)."""
        if not self._stop.is_set():
            self._stop_reason = reason
            self._stop_asked = time.monotonic()
            self._stop.set()
        if self._thread is not None and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def duration(self) -> float:
        """s of simulated time recorded."""
        t = self.writer.last_time
        return 0.0 if t is None else max(0.0, t - self.start_time)

    @property
    def size(self) -> int:
        return self.writer.size

    def sealed(self) -> tuple[int, bytes]:
        """(bytes of data on disk, the end written after them): the file as of its last flush."""
        return self.writer.file.sealed()

    def info(self) -> dict:
        return {"state": self.state, "reason": self.reason, "start": iso(self.started),
                "start_unix": self.started, "duration": self.duration, "size": self.size, "rows": self.writer.rows,
                "messages": self.writer.messages, "rate_hz": self.rate_hz, "rows_lost": self.rows_lost}

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        last_flush = time.monotonic()
        try:
            while not self._stop.wait(POLL):
                why = self._pump()
                if why is None and time.monotonic() - last_flush >= FLUSH_PERIOD:
                    self.writer.flush()
                    last_flush = time.monotonic()
                    why = self.room() if self.room is not None else None
                if why is not None:
                    self._stop_reason = why
                    break
            self._finish(self._stop_reason)
        except DiskFull as exc:
            self._abandon(f"the disk is full ({exc.strerror}); the file holds the data up to its last flush, "
                          f"t = {self.start_time + self.duration:.3f} s, without the input log")
        except Exception as exc:  # noqa: BLE001 - a recording that breaks says why and leaves the session alone
            log.exception("recording %s failed", self.path)
            self._abandon(f"the recording failed: {type(exc).__name__}: {exc}")
        finally:
            self._done.set()
            self._drainer.join()
            self.reader.close()
            self.cpu_seconds = time.thread_time()  # this thread's CPU time: what recording cost the server
            self.ended = time.time()
            if self.on_end is not None:
                self.on_end(self)

    def _pump(self) -> str | None:
        """Take the rows and the log, write them; why to stop, or None."""
        take = self._take()
        self._process()
        if take.ended is not None:
            return take.ended
        if self._gap:
            return (f"rows were lost: the recorder fell more than the ring's {self.loop.period_ring.capacity} "
                    "periods behind (the recording ends before them)")
        status = self.loop.control()
        if status.state == "failed":
            return f"the control loop failed: {status.last_error}"
        if self.max_bytes is not None and self._at_cap():
            return f"it reached the per-recording cap of {self.max_bytes / 2**20:g} MiB"
        return None

    def _at_cap(self) -> bool:
        """Has the file reached ``max_bytes``? The chunk in progress is compressed only when
        flushed, so once its raw bytes could reach the cap it is flushed to learn its size:
        the cap is overshot by at most one take's data."""
        w = self.writer
        if w.file.tell() + w.unflushed >= self.max_bytes:
            w.flush()
        return w.file.tell() >= self.max_bytes

    def _drain_run(self) -> None:
        while not self._done.wait(POLL):
            self._drain()

    def _drain(self) -> None:
        """Copy the rows written since the last drain out of the ring."""
        with self._drain_lock:
            rows = self.reader.take()
            if rows.shape[0]:
                self._drained.append((self.reader.position - rows.shape[0], rows))

    def _take(self) -> LogTake:
        """The rows drained so far into the backlog (up to a gap, or to the log's end), then
        the log: every command before those rows is in it (journaled before it was applied)."""
        self._drain()
        with self._drain_lock:
            blocks, self._drained = self._drained, []
        for pos, rows in blocks:
            if self._gap:
                break
            if pos != self._next:  # rows pos .. were overwritten before they were copied
                self.rows_lost += pos - self._next
                self._gap = True
                break
            self._backlog = np.concatenate([self._backlog, rows]) if self._backlog.shape[0] else rows
            self._next = pos + rows.shape[0]
        take = self.loop.take_log()
        self.events.known(take.commands)
        if take.ring_end is not None and self._next > take.ring_end:  # rows of after the log's end
            cut = self._backlog.shape[0] - (self._next - take.ring_end)
            self._backlog, self._next = self._backlog[:max(0, cut)], take.ring_end
        return take

    def _process(self, deadline: float | None = None) -> None:
        """Log and write the backlog, a block at a time, until it is done, a stop is asked
        for (``deadline`` None: the stop then takes over) or ``deadline`` (monotonic s)."""
        while self._backlog.shape[0]:
            if deadline is None and self._stop.is_set() or deadline is not None and time.monotonic() > deadline:
                return
            block, self._backlog = self._backlog[:BLOCK], self._backlog[BLOCK:]
            self.events.add(block)
            steps = self.layout.field(block, "steps")[:, 0].astype(np.int64)
            kept = [keep_step(int(s), self.dt, self.rate_hz) for s in steps.tolist()]
            if any(kept):
                self.writer.write_rows(block[np.array(kept)])
            self.written_step = int(steps[-1])

    def _finish(self, reason: str) -> None:
        take = self.loop.stop_log()
        self._take()
        self.events.known(take.commands)
        asked = self._stop_asked if self._stop_asked is not None else time.monotonic()
        self._process(asked + STOP_BUDGET)
        dropped = self._backlog.shape[0]
        if dropped:
            reason += (f" (the last {dropped} rows, {dropped * self.dt:.3f} s, were not recorded: the recorder was "
                       "behind)")
            self.rows_lost += dropped
            self._backlog = self._backlog[:0]
        self.writer.close(self._input_log(), self._end_metadata(reason))
        self.state, self.reason = "stopped", reason

    def _abandon(self, reason: str) -> None:
        try:
            self.loop.stop_log()
        except Exception:  # noqa: BLE001 - the loop may be gone
            pass
        self.writer.abandon()
        self.state, self.reason = "failed", reason

    # ------------------------------------------------------------------ what the file says
    def _start_metadata(self) -> dict:
        return start_metadata(self.loop.scene, self.loop.snapshot().solver.name, self.rate_hz, self.start_checkpoint,
                              self.started, self.metadata)

    def _end_metadata(self, reason: str) -> dict:
        return end_metadata(self.writer, reason, self.written_step, self.duration, self.rows_lost)

    def _input_log(self) -> dict:
        return input_log(self.loop.scene, self.start_checkpoint, self.events.events, self.rate_hz, self.written_step)
