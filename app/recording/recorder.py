"""Recording a control loop's periods to MCAP, off the control loop and off the server's thread.

The control loop (thread or process) writes every period's row to its period ring. Here, in
the server, a thread copies new rows out of the ring every ``POLL`` s, and another takes the
loop's log of commands and sends both, in order, to a process of the recording's own
(``encoder``), which makes the input log of them (``events``: each row's command count says
which of the loop's journaled commands came before its step), encodes, writes and flushes
the file (at least every ``encoder.FLUSH_PERIOD`` s: it is a complete MCAP up to then). So
the server's process spends a copy of the rows on a recording, not the Python time of its
thousands of messages a second: device replies and API answers do not wait for them. The
rows and the log are made of the same rows, so the log covers exactly the rows written,
whatever the machine's load: a restarted control process continues the ring's steps, and a
recording process that falls behind writes late (the rows wait in the pipe and in its
memory), never wrongly.

It stops when asked, when the loop's log ends (a reset, the loop stopped), when the loop has
failed, at the per-recording cap (``max_bytes``, the recording process says), when
``room()`` says there is no room (the store's total cap, a disk near full), when the disk
refuses a write, when rows were lost (the copy more than a ring behind: the rows after the
gap could not be logged exactly), or when the recording process dies; ``reason`` says
which. A stop asked for writes the rows taken so far for at most ``encoder.STOP_BUDGET`` s
(the rest is not recorded, and the end metadata counts it in ``rows_lost``), then closes the
file with its input log: the stop returns with the file complete.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..runtime import forkserver
from ..runtime.inputlog import LogTake
from ..runtime.interface import ControlLoop
from .channels import ChannelSet
from .encoder import (
    STOP_BUDGET,
    AtCap,
    Closed,
    Commands,
    Failed,
    Finish,
    Images,
    Job,
    Opened,
    Progress,
    Rows,
    recorder_main,
)
from .images import ImageChannels
from .writer import PROVISIONAL_END, iso, start_metadata

log = logging.getLogger("vfi_teleop.recorder")

POLL = 0.05  # s between two takes of the ring (50 rows at 1 kHz; the ring holds 4 s)
START_TIMEOUT = 30.0  # s for the recording process to open its file
CLOSE_TIMEOUT = STOP_BUDGET + 10.0  # s for it to close the file once told to


class Recorder:
    """Records ``loop`` to ``path``; ``start`` it, ``stop`` it, read ``state``, ``reason`` and
    ``info``. ``metadata``: what the caller knows (scene file, overrides, ids); ``on_end``
    is called once the file is closed. ``images``: a drawing render process of the loop
    (``app.render.process.RenderProcess``) whose images to record too, or None."""

    def __init__(self, loop: ControlLoop, path: str | Path, metadata: dict, rate_hz: float | None = None,
                 max_bytes: int | None = None, room: Callable[[], str | None] | None = None,
                 on_end: Callable[[Recorder], None] | None = None, images=None):
        self.loop, self.path, self.rate_hz, self.images = loop, Path(path), rate_hz, images
        self._images: list[Images] = []  # images received, not yet sent
        self.max_bytes, self.room, self.on_end = max_bytes, room, on_end
        self.metadata = dict(metadata)
        self.layout = loop.period_layout
        self.state = "recording"  # then "stopped" (see reason) or "failed" (the file could not be finished)
        self.reason: str | None = None
        self.started = time.time()
        self.ended: float | None = None
        self._stop = threading.Event()
        self._stop_reason = "the recording was stopped"
        self._thread: threading.Thread | None = None
        self._drained: list[tuple[int, np.ndarray]] = []  # (ring position of the first, rows) not yet sent
        self._drain_lock = threading.Lock()
        self._done = threading.Event()
        self._next = 0  # ring position of the next row the recording needs
        self._gap = False  # rows were lost: the recording ends before them
        self.rows_lost = 0
        self.cpu_seconds: float | None = None  # the recording's CPU time: its process's and this thread's
        self.server_cpu_seconds: float | None = None  # this thread's: what the recording costs the server
        self._progress = Progress((0, b""), 0, 0, 0, None, 0)
        self._at_cap: str | None = None

    # ------------------------------------------------------------------ control
    def start(self) -> Recorder:
        """Start the recording process, logging and taking rows (raises, with nothing left
        running, if the file cannot be opened)."""
        if self.images is not None:  # first: the images of the first periods are known to come
            self.images.subscribe(self._image)
        try:
            start = self.loop.start_log()
        except BaseException:
            self._unsubscribe()
            raise
        self.start_checkpoint = start.checkpoint
        self.start_time = start.checkpoint.t
        self.reader = self.loop.period_ring.reader(at=start.ring_count)
        self._next = start.ring_count
        self._progress = Progress((0, PROVISIONAL_END), 0, 0, 0, None, start.steps)
        try:
            self._spawn(start)
        except BaseException:
            self._unsubscribe()
            self.loop.stop_log()
            self.reader.close()
            raise
        self._thread = threading.Thread(target=self._run, name=f"recorder-{self.path.stem}", daemon=True)
        self._drainer = threading.Thread(target=self._drain_run, name=f"recorder-ring-{self.path.stem}", daemon=True)
        self._thread.start()
        self._drainer.start()
        return self

    def _spawn(self, start) -> None:
        scene = self.loop.scene
        job = Job(self.path, ChannelSet.for_robots(self.layout, self.loop.rig.robots, scene), self._start_metadata(),
                  self.layout, start, scene.model_dump(), self.rate_hz, scene.controller.dt, self.max_bytes,
                  ImageChannels(self.images.infos) if self.images is not None else None,
                  self.images.rate_hz if self.images is not None else 30.0)
        ctx = forkserver.control_context()
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=recorder_main, args=(child, job), name=f"recorder-{self.path.stem}",
                                 daemon=True)
        self._proc.start()
        child.close()
        try:
            msg = self._conn.recv() if self._conn.poll(START_TIMEOUT) else Failed(f"no answer in {START_TIMEOUT:.0f} s")
        except (EOFError, OSError):
            msg = Failed(f"the recording process {self._exit()}")
        if not isinstance(msg, Opened):
            forkserver.kill(self._proc)
            self._conn.close()
            raise OSError(f"cannot record to {self.path.name}: {msg.reason}")

    def stop(self, reason: str = "the recording was stopped", timeout: float = 10.0) -> None:
        """Stop and close the file (returns once it is closed, or after ``timeout`` s)."""
        if not self._stop.is_set():
            self._stop_reason = reason
            self._stop.set()
        if self._thread is not None and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def pid(self) -> int:
        """The recording process's."""
        return self._proc.pid

    @property
    def duration(self) -> float:
        """s of simulated time recorded."""
        t = self._progress.last_time
        return 0.0 if t is None else max(0.0, t - self.start_time)

    @property
    def size(self) -> int:
        return self._progress.size

    def sealed(self) -> tuple[int, bytes]:
        """(bytes of data on disk, the end written after them): the file as of its last flush."""
        return self._progress.sealed

    def info(self) -> dict:
        p = self._progress
        return {"state": self.state, "reason": self.reason, "start": iso(self.started),
                "start_unix": self.started, "duration": self.duration, "size": p.size, "rows": p.rows,
                "messages": p.messages, "rate_hz": self.rate_hz, "rows_lost": self.rows_lost,
                "images": None if self.images is None else p.images,
                "images_lost": None if self.images is None else p.images_lost}

    def _image(self, image) -> None:
        """An image period (in the render process's thread; no JPEG: not drawn): sent with the next rows."""
        with self._drain_lock:
            self._images.append(Images(image.step, image.time, image.jpegs))

    def _unsubscribe(self) -> None:
        if self.images is not None:
            self.images.unsubscribe(self._image)

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        last_room = time.monotonic()
        try:
            while not self._stop.wait(POLL):
                why = self._send()
                if why is None and self.room is not None and time.monotonic() - last_room >= 0.5:
                    why, last_room = self.room(), time.monotonic()
                if why is not None:
                    self._stop_reason = why
                    break
            self._finish(self._stop_reason)
        except _Ended as exc:
            self._abandon(str(exc))
        except Exception as exc:  # noqa: BLE001 - a recording that breaks says why and leaves the session alone
            log.exception("recording %s failed", self.path)
            self._abandon(f"the recording failed: {type(exc).__name__}: {exc}")
        finally:
            self._unsubscribe()
            self._done.set()
            self._drainer.join()
            self.reader.close()
            self._conn.close()
            forkserver.exit_status(self._proc, 2.0)
            self.server_cpu_seconds = time.thread_time()
            self.cpu_seconds = self.server_cpu_seconds + (self.cpu_seconds or 0.0)
            self.ended = time.time()
            if self.on_end is not None:
                self.on_end(self)

    def _send(self) -> str | None:
        """Send the rows and the log taken since the last call; why to stop, or None."""
        take = self._take()
        self._hear()
        if take.ended is not None:
            return take.ended
        if self._gap:
            return (f"rows were lost: the recorder fell more than the ring's {self.loop.period_ring.capacity} "
                    "periods behind (the recording ends before them)")
        status = self.loop.control()
        if status.state == "failed":
            return f"the control loop failed: {status.last_error}"
        return self._at_cap

    def _hear(self, wait: float = 0.0):
        """Take in what the recording process said (``wait`` s for the first); the last message."""
        msg = None
        try:
            while self._conn.poll(wait):
                msg, wait = self._conn.recv(), 0.0
                if isinstance(msg, Progress):
                    self._progress = msg
                elif isinstance(msg, AtCap):
                    self._at_cap = msg.reason
                elif isinstance(msg, Closed):
                    self._progress = msg.progress
                    return msg
                elif isinstance(msg, Failed):
                    raise _Ended(msg.reason)
        except (EOFError, OSError):
            raise _Ended(f"the recording process {self._exit()}; the file holds the data up to its last flush, "
                         f"t = {self.start_time + self.duration:.3f} s, without the input log") from None
        return msg

    def _exit(self) -> str:
        code = forkserver.exit_status(self._proc, 1.0)
        if code is not None and code < 0:
            return f"was killed by signal {-code}"
        return "ended" if code is None else f"exited with code {code}"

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
        """Send the rows drained so far (up to a gap, or to the log's end), after the log:
        every command before those rows is in it (journaled before it was applied)."""
        self._drain()
        with self._drain_lock:
            blocks, self._drained = self._drained, []
        rows = []
        for pos, block in blocks:
            if self._gap:
                break
            if pos != self._next:  # rows pos .. were overwritten before they were copied
                self.rows_lost += pos - self._next
                self._gap = True
                break
            rows.append(block)
            self._next = pos + block.shape[0]
        rows = np.concatenate(rows) if rows else np.empty((0, self.layout.size))
        take = self.loop.take_log()
        if take.ring_end is not None and self._next > take.ring_end:  # rows of after the log's end
            rows, self._next = rows[:max(0, rows.shape[0] - (self._next - take.ring_end))], take.ring_end
        if take.commands:
            self._tell(Commands(take.commands))
        if rows.shape[0]:
            self._tell(Rows(rows))
        with self._drain_lock:
            images, self._images = self._images, []
        for im in images:
            self._tell(im)
        return take

    def _tell(self, msg) -> None:
        """Send ``msg`` to the recording process; if it is gone, why (``_Ended``)."""
        try:
            self._conn.send(msg)
        except OSError:
            self._hear()  # what it said before it ended (a full disk), else that it died
            raise _Ended(f"the recording process {self._exit()}") from None

    def _finish(self, reason: str) -> None:
        last = self.loop.stop_log()  # the commands since the last take: before the rows still to take
        if last.commands:
            self._tell(Commands(last.commands))
        self._unsubscribe()  # the images drawn up to now go with the last rows
        self._take()
        self._tell(Finish(reason, self.rows_lost))
        deadline = time.monotonic() + CLOSE_TIMEOUT
        while True:
            msg = self._hear(wait=max(0.0, deadline - time.monotonic()))
            if isinstance(msg, Closed):
                break
            if time.monotonic() >= deadline:
                forkserver.kill(self._proc)
                raise _Ended(f"the recording process did not close the file in {CLOSE_TIMEOUT:.0f} s; it holds the "
                             "data up to its last flush, without the input log")
        self.rows_lost, self.cpu_seconds = msg.rows_lost, msg.cpu_seconds
        self.state, self.reason = "stopped", msg.reason

    def _abandon(self, reason: str) -> None:
        try:
            self.loop.stop_log()
        except Exception:  # noqa: BLE001 - the loop may be gone
            pass
        forkserver.kill(self._proc)
        self.state, self.reason = "failed", reason

    def _start_metadata(self) -> dict:
        return start_metadata(self.loop.scene, self.loop.snapshot().solver.name, self.rate_hz, self.start_checkpoint,
                              self.started, self.metadata)


class _Ended(Exception):
    """The recording process failed or died (the message says how)."""
