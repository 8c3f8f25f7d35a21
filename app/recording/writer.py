"""Writing a recording as MCAP (the ``mcap`` library, ROS 2 profile), complete after every flush.

MCAP ends with a footer; a file whose writer was killed has none, and most readers then
refuse it. So each ``flush`` ends the chunk in progress (the ``mcap`` writer's own flush) and
writes, after it, a provisional end: a DataEnd, a Footer without a summary and the closing
magic bytes. The next flush writes its data over that end and a new end after it, in one
``pwrite``. Between flushes the file on disk is therefore a complete, unindexed MCAP that
``mcap.reader.make_reader`` reads (it falls back to reading the records in order) and that
ends at the last flush: a process killed at any moment loses at most the data since then. A
kill during the write itself can leave a partial chunk after the last complete one, which
``reader`` (mcap's stream reader) reads up to. ``close`` writes the real summary and
footer (indexed: seeking readers, Foxglove, ros2 bag).

A write the disk refuses (ENOSPC, a quota) puts the previous end back and truncates the file
to it, so the file stays the complete MCAP of the last flush, and raises ``DiskFull``.
"""

from __future__ import annotations

import errno
import json
import os
import threading
import time
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, MCAP0_MAGIC, CompressionType, Writer

from ..sim.checkpoint import Checkpoint
from . import msgdef
from .channels import ChannelSet
from .images import ImageChannels

CHUNK_BYTES = 8 * 1024 * 1024  # a chunk is closed by ``flush`` (at least once a second), not by its size
METADATA = "vfi_teleop"  # the metadata record of the start (scene, overrides, versions, layout)
END_METADATA = "vfi_teleop_end"  # the one of the end (why it stopped, rows, losses)
INPUT_LOG = "input_log.json"  # the attachment: the commands and the checkpoint they start from
FORMAT_VERSION = 1


def project_version() -> str:
    try:
        return version("vfi-teleop")
    except PackageNotFoundError:  # pragma: no cover - run from a source tree without installing
        return "unknown"


def _provisional_end() -> bytes:
    rb = RecordBuilder()
    DataEnd(data_section_crc=0).write(rb)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(rb)
    return rb.end() + MCAP0_MAGIC


PROVISIONAL_END = _provisional_end()


class DiskFull(OSError):
    """The disk (or a quota) refused a write; the file is the complete MCAP of the last flush."""


class SealedFile:
    """The stream the ``mcap`` writer writes to: bytes are kept in memory until ``seal`` writes
    them, with an end after them, where the previous end was (see the module docstring)."""

    def __init__(self, path: Path):
        self.fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        self.pos = 0  # bytes of data on disk (the end written after them is not counted)
        self.end = b""
        self._buf = bytearray()
        self._lock = threading.Lock()  # pos and end change together (``sealed`` reads them from another thread)

    def write(self, data) -> int:
        self._buf += data
        return len(data)

    def tell(self) -> int:
        return self.pos + len(self._buf)

    def flush(self) -> None:
        """The ``mcap`` writer's flush of its stream; ``seal`` is what writes."""

    @property
    def size(self) -> int:
        """Bytes of the file on disk now."""
        return self.pos + len(self.end)

    def sealed(self) -> tuple[int, bytes]:
        """(bytes of data on disk, the end written after them): the file as of the last seal
        (the data bytes never change; the end is overwritten by the next seal)."""
        with self._lock:
            return self.pos, self.end

    def seal(self, end: bytes = PROVISIONAL_END) -> None:
        """Write the buffered bytes and ``end`` after them, over the previous end."""
        data = bytes(self._buf) + end
        try:
            n = os.pwrite(self.fd, data, self.pos)
            if n != len(data):
                raise OSError(errno.ENOSPC, "short write")
            os.fdatasync(self.fd)
        except OSError as exc:
            self._restore()
            if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
                raise DiskFull(exc.errno, f"the disk refused the recording's data ({os.strerror(exc.errno)})") from None
            raise
        with self._lock:
            self.pos += len(self._buf)
            self.end = end
        self._buf.clear()

    def _restore(self) -> None:
        """The file as of the last seal (a failed write may have overwritten its end)."""
        self._buf.clear()
        try:
            os.pwrite(self.fd, self.end, self.pos)
            os.ftruncate(self.fd, self.pos + len(self.end))
        except OSError:
            os.ftruncate(self.fd, self.pos)  # shrinking needs no space; the data ends at the last chunk

    def close(self) -> None:
        os.close(self.fd)


class RecordingWriter:
    """An MCAP recording of one scene's channels: ``write_rows`` period rows (and ``write_images``
    of its camera, ``images``: ``ImageChannels`` or None), ``flush`` at least once a second,
    ``close`` with the input log. ``metadata``: the start's metadata record (str values; dicts and
    lists are written as JSON)."""

    def __init__(self, path: str | Path, channels: ChannelSet, metadata: dict, images: ImageChannels | None = None):
        self.path = Path(path)
        self.channels, self.images = channels, images
        self.file = SealedFile(self.path)
        self.mcap = Writer(self.file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self.mcap.start(profile="ros2", library=f"vfi-teleop/{project_version()} {LIBRARY_IDENTIFIER}")
        every = channels.channels + (images.channels if images is not None else [])
        schemas = {t: self.mcap.register_schema(t, SchemaEncoding.ROS2, msgdef.ros2msg(t).encode())
                   for t in dict.fromkeys(c.type for c in every)}
        ids = [self.mcap.register_channel(c.topic, MessageEncoding.CDR, schemas[c.type]) for c in every]
        self.ids, self.image_ids = ids[:len(channels.channels)], ids[len(channels.channels):]
        self.mcap.add_metadata(METADATA, _strings(metadata))
        self.messages = 0
        self.image_count = 0  # periods whose images were written
        self.rows = 0
        self.unflushed = 0  # message bytes added since the last flush, before compression
        self.last_time = None  # s: simulated time of the last row written
        self.closed = False
        self.file.seal()

    @property
    def size(self) -> int:
        """Bytes on disk."""
        return self.file.size

    def write_rows(self, rows) -> None:
        """Period rows (k, layout.size), in order of their steps."""
        add, ids = self.mcap.add_message, self.ids
        messages = self.channels.encode(rows)
        n = 0
        for i, ns, seq, data in messages:
            add(ids[i], ns, data, ns, seq)
            n += len(data)
        self.messages += len(messages)
        self.unflushed += n
        if rows.shape[0]:
            self.rows += rows.shape[0]
            self.last_time = self.channels.layout.view(rows[-1]).head.time

    def write_images(self, step: int, time: float, jpegs) -> None:
        """A period's images (a JPEG per eye, left first) and camera_info, stamped with its ``time`` (s)."""
        ns = int(round(time * 1e9))
        for i, log_ns, seq, data in self.images.encode(step, ns, jpegs):
            self.mcap.add_message(self.image_ids[i], log_ns, data, log_ns, seq)
            self.unflushed += len(data)
            self.messages += 1
        self.image_count += 1

    def flush(self) -> None:
        """Close the chunk in progress and make the file on disk end here (DiskFull if it cannot)."""
        self.mcap.flush()
        self.file.seal()
        self.unflushed = 0

    def close(self, input_log: dict | None, end: dict) -> None:
        """The input log as an attachment, the end's metadata, the summary and footer. On a full
        disk the file stays as of the last flush (DiskFull)."""
        if self.closed:
            return
        self.closed = True
        try:
            self.mcap.flush()
            if input_log is not None:
                self.mcap.add_attachment(0, 0, INPUT_LOG, "application/json", json.dumps(input_log).encode())
            self.mcap.add_metadata(END_METADATA, _strings(end))
            self.mcap.finish()
            self.file.seal(b"")
        finally:
            self.file.close()

    def abandon(self) -> None:
        """Close the file as it is on disk (after a DiskFull: complete as of the last flush)."""
        if not self.closed:
            self.closed = True
            self.file.close()


def start_metadata(scene, solver: str, rate_hz: float | None, start: Checkpoint, started: float,
                   extra: dict) -> dict:
    """The start's metadata record: the scene as run (JSON), the solver, the rate, the wall
    clock at the start, the step and time the recording starts from, and ``extra`` (the scene
    file's text, overrides, ids: what the caller knows)."""
    return {"format": "vfi-teleop recording", "format_version": str(FORMAT_VERSION),
            "project_version": project_version(), "scene_id": scene.id, "scene": scene.model_dump(),
            "solver": solver, "dt": repr(scene.controller.dt),
            "rate_hz": "null" if rate_hz is None else repr(float(rate_hz)),
            "wall_clock_start": iso(started), "wall_clock_start_unix_ns": str(int(started * 1e9)),
            "start_step": str(start.steps), "start_time": repr(start.t),
            "time": "header stamps and log times are the session's simulated time (ns); the MCAP sequence is the step",
            **extra}


def end_metadata(writer: RecordingWriter, reason: str, end_step: int, duration: float, rows_lost: int = 0,
                 images_lost: int = 0) -> dict:
    """The end's metadata record (``images`` and ``images_lost`` when the recording has images)."""
    out = {"reason": reason, "wall_clock_end": iso(time.time()), "rows": str(writer.rows),
           "messages": str(writer.messages), "rows_lost": str(rows_lost), "end_step": str(end_step),
           "duration": repr(duration)}
    if writer.images is not None:
        out |= {"images": str(writer.image_count), "images_lost": str(images_lost)}
    return out


def iso(t: float) -> str:
    """A wall-clock time (s since the epoch) in ISO 8601, UTC."""
    return datetime.fromtimestamp(t, timezone.utc).isoformat(timespec="milliseconds")


def _strings(data: dict) -> dict[str, str]:
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}
