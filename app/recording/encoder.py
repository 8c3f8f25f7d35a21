"""The recording process: a served loop's rows and commands in, an MCAP file out.

Encoding a period's messages and writing them (``writer``) costs Python time per message,
thousands a second at 1 kHz. In the server's process that time would be taken from its event
loop (one interpreter lock), so device replies and API answers would wait for it. So the
recorder (``recorder``, in the server) only copies rows out of the loop's ring and takes the
loop's log, and sends them here; this process makes the input log (``events``), encodes,
writes and flushes the file, and says how far it got.

The messages, one module for both ends (as ``runtime.protocol``):

- to this process: ``Commands`` (numbered, before the rows that follow them), ``Rows`` (the
  next rows, in order, none missing), ``Images`` (an image period's endoscope images from the
  render process, in order of their steps; none: a period it did not draw), ``Finish`` (write
  what came within ``STOP_BUDGET`` s, then close the file with its input log);
- from it: ``Opened`` or ``Failed`` at the start, ``Progress`` after every flush,
  ``AtCap`` once the file reaches its cap, then ``Closed`` or ``Failed``.

The images go into the file in step order: the rows are written up to an image period (every
``keep_step`` period at ``image_rate_hz``), then its images, then the rows after it. An image
period's row whose images have not come yet waits for them (or for the render process saying it
did not draw it) for at most ``IMAGE_WAIT`` s; an image that comes after its place is gone is
dropped. ``images_lost`` counts the image periods of the rows written without their images.
"""

from __future__ import annotations

import os
import queue
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..runtime.protocol import State
from ..sim.commands import Command
from ..sim.period import PeriodLayout
from .channels import ChannelSet, keep_step
from .events import EventLog, input_log, record_block
from .images import ImageChannels
from .writer import DiskFull, RecordingWriter, end_metadata

FLUSH_PERIOD = 0.5  # s: the file is complete on disk at least this often
STOP_BUDGET = 0.5  # s: how long a stop may spend writing the rows that came before it
BLOCK = 200  # rows encoded at once
GONE = object()  # the inbox's end: the server closed the pipe
IMAGE_WAIT = 0.3  # s an image period's row waits for its images (the file on disk then lags at most this more)


@dataclass(frozen=True)
class Job:
    """What the process records: the file, its channels and start metadata, the rows' layout,
    the state the log starts from, the scene (its dump) and rate of the input log, the cap."""

    path: Path
    channels: ChannelSet
    metadata: dict
    layout: PeriodLayout
    start: State
    scene: dict
    rate_hz: float | None
    dt: float
    max_bytes: int | None
    images: ImageChannels | None = None  # the camera's channels (None: no images)
    image_rate_hz: float = 30.0  # the image periods: ``keep_step`` at this rate


@dataclass(frozen=True)
class Commands:
    commands: dict[int, Command]


@dataclass(frozen=True)
class Rows:
    rows: np.ndarray


@dataclass(frozen=True)
class Images:
    step: int
    time: float  # s, the period's
    jpegs: tuple[bytes, ...]  # per eye, left first; none: the render process did not draw this period


@dataclass(frozen=True)
class Finish:
    reason: str
    rows_lost: int  # rows the server could not copy out of the ring in time (the recording ends before them)


@dataclass(frozen=True)
class Opened:
    pass


@dataclass(frozen=True)
class Progress:
    """The file as of its last flush: bytes of data on disk and the end written after them,
    its size, the rows and messages written, the time of the last row, the last step."""

    sealed: tuple[int, bytes]
    size: int
    rows: int
    messages: int
    last_time: float | None
    written_step: int
    images: int = 0  # image periods written with their images
    images_lost: int = 0  # image periods written without


@dataclass(frozen=True)
class AtCap:
    reason: str


@dataclass(frozen=True)
class Closed:
    reason: str
    progress: Progress
    rows_lost: int  # the server's, and the rows that came before the stop but were not written within its budget
    cpu_seconds: float  # this process's


@dataclass(frozen=True)
class Failed:
    reason: str


def recorder_main(conn, job: Job) -> None:
    """The process (module docstring); ends when the file is closed or cannot be written."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the server stops it
    try:
        writer = RecordingWriter(job.path, job.channels, job.metadata, job.images)
    except Exception as exc:  # noqa: BLE001 - said to the server, which raises it to the caller
        conn.send(Failed(f"{type(exc).__name__}: {exc}"))
        return
    conn.send(Opened())
    Encoder(conn, job, writer).run()


class Encoder:
    """Logs and writes the rows as they come, a block at a time; a thread of its own receives."""

    def __init__(self, conn, job: Job, writer: RecordingWriter):
        self.conn, self.job, self.writer = conn, job, writer
        self.events = EventLog(job.layout, job.start)
        self.written_step = job.start.steps
        self.backlog: list[np.ndarray] = []
        self.images: dict[int, Images] = {}  # step -> its images, waiting for the rows up to it
        self.resolved = -1  # the last image period the render process answered for (images or none)
        self.images_lost = 0
        self._waiting: tuple[int, float] | None = None  # (image period waited for, since: monotonic)
        self.inbox: queue.Queue = queue.Queue()
        self.at_cap = False
        threading.Thread(target=self._receive, name="recorder-inbox", daemon=True).start()

    def _receive(self) -> None:
        try:
            while True:
                self.inbox.put(self.conn.recv())
        except (EOFError, OSError):
            self.inbox.put(GONE)

    def run(self) -> None:
        try:
            finish = self._record()
            if finish is None:  # the server is gone: the file stays complete as of its last flush
                self.writer.abandon()
                return
            self._close(finish)
        except DiskFull as exc:
            self.writer.abandon()
            self._say(Failed(f"the disk is full ({exc.strerror}); the file holds the data up to its last flush, "
                             f"t = {self._time():.3f} s, without the input log"))
        except Exception as exc:  # noqa: BLE001 - a recording that breaks says why
            self.writer.abandon()
            self._say(Failed(f"the recording failed: {type(exc).__name__}: {exc}"))

    def _record(self) -> Finish | None:
        """Until Finish or the server is gone (None)."""
        last_flush = time.monotonic()
        while True:
            msg = self._next(wait=not self.backlog or self._waiting is not None)
            if msg is None and self.backlog:
                self._write_block()
            elif isinstance(msg, Finish) or msg is GONE:
                return None if msg is GONE else msg
            if time.monotonic() - last_flush >= FLUSH_PERIOD:
                self.writer.flush()
                self._say(self.progress())
                last_flush = time.monotonic()
            self._check_cap()

    def _next(self, wait: bool):
        """The next message, taken in (Commands, Rows); None when none came (``wait``: for up
        to FLUSH_PERIOD s); GONE when the server is gone."""
        try:
            msg = self.inbox.get(timeout=FLUSH_PERIOD) if wait else self.inbox.get_nowait()
        except queue.Empty:
            return None
        if isinstance(msg, Commands):
            self.events.known(msg.commands)
        elif isinstance(msg, Rows):
            self.backlog.append(msg.rows)
        elif isinstance(msg, Images):
            self.resolved = max(self.resolved, msg.step)
            if self._waiting is not None and self._waiting[0] <= self.resolved:
                self._waiting = None  # the rows go on
            if msg.jpegs and msg.step > self.written_step:
                self.images[msg.step] = msg
        return msg

    def _write_block(self, wait: bool = True) -> None:
        """Up to BLOCK rows of the backlog, each image period's images right after its row (``_writable``
        says how many rows go now)."""
        rows = self.backlog[0][:BLOCK]
        n = self._writable(rows, wait)
        if n == 0:
            return
        self.backlog[0] = self.backlog[0][n:]
        if not self.backlog[0].shape[0]:
            self.backlog.pop(0)
        self.written_step = record_block(rows[:n], self.events, self.writer, self.job.dt, self.job.rate_hz)
        if self.job.images is not None and keep_step(self.written_step, self.job.dt, self.job.image_rate_hz):
            im = self.images.pop(self.written_step, None)
            if im is None:
                self.images_lost += 1
            else:
                self.writer.write_images(im.step, im.time, im.jpegs)

    def _writable(self, rows: np.ndarray, wait: bool) -> int:
        """How many of ``rows`` to write now: those before the first image period; that period's row
        (its images go right after it) once its images came, the render process said it did not draw
        it, or it waited IMAGE_WAIT s (``wait`` False: at once); 0 while it waits."""
        if self.job.images is None:
            return rows.shape[0]
        steps = self.job.layout.view(rows).head.steps.astype(np.int64).tolist()
        dt, rate = self.job.dt, self.job.image_rate_hz
        first = next((i for i, k in enumerate(steps) if keep_step(k, dt, rate)), None)
        if first is None:
            return rows.shape[0]
        if first > 0:
            return first
        now = time.monotonic()
        if wait and self.resolved < steps[0]:
            if self._waiting is None or self._waiting[0] != steps[0]:
                self._waiting = (steps[0], now)
            if now - self._waiting[1] < IMAGE_WAIT:
                return 0
        self._waiting = None
        return 1

    def _check_cap(self) -> None:
        """Once the file could have reached ``max_bytes``, flush to learn its size (the chunk in
        progress is compressed only then): the cap is overshot by at most one flush's data."""
        w, cap = self.writer, self.job.max_bytes
        if cap is None or self.at_cap or w.file.tell() + w.unflushed < cap:
            return
        w.flush()
        if w.file.tell() >= cap:
            self.at_cap = True
            self._say(AtCap(f"it reached the per-recording cap of {cap / 2**20:g} MiB"))

    def _close(self, finish: Finish) -> None:
        """Write the rows that came before the stop for at most STOP_BUDGET s, then close the
        file with its input log."""
        deadline, reason = time.monotonic() + STOP_BUDGET, finish.reason
        while self.backlog and time.monotonic() < deadline:
            self._write_block(wait=False)
        dropped = sum(r.shape[0] for r in self.backlog)
        if dropped:
            reason += (f" (the last {dropped} rows, {dropped * self.job.dt:.3f} s, were not recorded: the recorder was "
                       "behind)")
        log = input_log(self.job.scene, self.job.start.checkpoint, self.events.events, self.job.rate_hz,
                        self.written_step)
        lost = finish.rows_lost + dropped
        self.writer.close(log, end_metadata(self.writer, reason, self.written_step, self._duration(), lost,
                                            self.images_lost))
        t = os.times()
        self._say(Closed(reason, self.progress(), lost, t.user + t.system))

    def progress(self) -> Progress:
        w = self.writer
        return Progress(w.file.sealed(), w.size, w.rows, w.messages, w.last_time, self.written_step, w.image_count,
                        self.images_lost)

    def _time(self) -> float:
        t = self.writer.last_time
        return self.job.start.checkpoint.t if t is None else t

    def _duration(self) -> float:
        return max(0.0, self._time() - self.job.start.checkpoint.t)

    def _say(self, msg) -> None:
        try:
            self.conn.send(msg)
        except (BrokenPipeError, OSError):
            pass  # the server is gone
