"""The recordings of a server's sessions: one folder on the server, bounded, never a client's path.

    <root>/<session id>/<recording id>.mcap   the recording (``app.recording.recorder``)
    <root>/<session id>/<recording id>.json   what the API lists about it

``root`` is ``serve --recordings-dir`` (default ``$VFI_TELEOP_DATA_DIR/recordings``, else
``$XDG_DATA_HOME/vfi-teleop/recordings``, else ``~/.local/share/vfi-teleop/recordings``).
A session records one recording at a time. Disk use is bounded three ways: a recording
stops at ``max_recording_bytes``; every recording stops, and none starts, once the folder
holds ``max_total_bytes``; and none goes on when the disk has less than ``reserve_bytes``
free (so it closes with its summary and input log before the disk is full). A recording
that stops says why (``reason``); one whose server stopped during it is listed as
``interrupted`` (its file is complete up to its last flush).

A recording of a session whose scene has a ``[camera]`` holds its endoscope images too when asked
(``start(..., images=True)``, the API's ``{"images": true}``; the store's ``images`` is the default,
off: drawing 30 images a second costs most of a core on a machine without a GPU). The session's
render process (``renders``, ``app.service.renders``) draws them and the recording takes every one
(``app.recording.images``). When the renderer cannot start, the recording goes on without images
and its info's ``images_unavailable`` says why.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import shutil
import threading
import time
from pathlib import Path

from ..recording.recorder import Recorder
from ..sim.scene import CATALOG
from .renders import SessionRenders

MiB = 2**20
MAX_RECORDING_BYTES = 1024 * MiB  # ~50 min of the dVRK scene at 1 kHz
MAX_TOTAL_BYTES = 10 * 1024 * MiB
RESERVE_BYTES = 64 * MiB


def default_dir() -> Path:
    if os.environ.get("VFI_TELEOP_DATA_DIR"):
        return Path(os.environ["VFI_TELEOP_DATA_DIR"]) / "recordings"
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "vfi-teleop" / "recordings"


class RecordingProblem(Exception):
    """A request about recordings that cannot be done: ``status`` (404 unknown, 409 busy, 422
    bad value, 507 no room), the message, the field and what is allowed."""

    def __init__(self, status: int, message: str, field: str | None = None, allowed=None):
        super().__init__(message)
        self.status, self.field, self.allowed = status, field, allowed


class RecordingStore:
    """See the module docstring."""

    def __init__(self, root: str | Path | None = None, max_recording_bytes: int = MAX_RECORDING_BYTES,
                 max_total_bytes: int = MAX_TOTAL_BYTES, reserve_bytes: int = RESERVE_BYTES,
                 renders: SessionRenders | None = None, images: bool = False):
        self.root = Path(root) if root is not None else default_dir()
        self.renders = renders if renders is not None else SessionRenders()
        self.images = images  # record a camera's images (a recording's own ``images`` overrides it)
        self.max_recording_bytes, self.max_total_bytes = max_recording_bytes, max_total_bytes
        self.reserve_bytes = reserve_bytes
        self._lock = threading.Lock()
        self._recorders: dict[tuple[str, str], Recorder] = {}  # this server's, running or ended

    # ------------------------------------------------------------------ operations
    def start(self, live, rate_hz: float | None = None, images: bool | None = None) -> dict:
        """Start recording session ``live`` (rate_hz: rows per second of simulated time, None: every period;
        ``images``: its camera's too, None: the store's default)."""
        dt = live.scene.controller.dt
        if rate_hz is not None and not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 1.0 / dt + 1e-9):
            raise RecordingProblem(422, f"rate_hz: must be in (0, {1.0 / dt:g}] (the control rate of scene "
                                   f"{live.scene_id!r}) or null for every control period, got {rate_hz!r}",
                                   "rate_hz", f"a number in (0, {1.0 / dt:g}] or null")
        render, no_images = self._render(live, self.images if images is None else images)  # waits for GL once
        with self._lock:
            busy = self._active(live.id)
            if busy is not None:
                raise RecordingProblem(409, f"session {live.id!r} is already recording ({busy}); stop it first with "
                                       f"POST /api/sessions/{live.id}/recordings/{busy}/stop", "rid", [busy])
            why = self._no_room()
            if why is not None:
                raise RecordingProblem(507, f"cannot start a recording: {why}", "recordings", None)
            rid = f"{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(2)}"
            folder = self.root / _safe(live.id)
            try:
                folder.mkdir(parents=True, exist_ok=True)
                rec = Recorder(live.loop, folder / f"{rid}.mcap", self._metadata(live, rid), rate_hz,
                               self.max_recording_bytes, self._no_room, self._ended, render)
                rec.rid, rec.sid, rec.scene_id, rec.no_images = rid, live.id, live.scene_id, no_images
                rec.start()
            except OSError as exc:
                raise RecordingProblem(507, f"cannot start a recording in the server's recordings folder: "
                                       f"{exc.strerror or exc}", "recordings", None) from None
            self._recorders[(live.id, rid)] = rec
        self._write_sidecar(rec)
        return self._info(rec)

    def stop(self, sid: str, rid: str) -> dict:
        """Stop a recording (a stopped one is left as it is); its info."""
        rec = self._recorders.get((sid, rid))
        if rec is None:
            return self.info(sid, rid)
        rec.stop()
        return self._info(rec)

    def stop_session(self, sid: str, reason: str) -> None:
        """Stop the session's recording, if any, and its render process (before its loop stops or changes)."""
        for (s, _), rec in list(self._recorders.items()):
            if s == sid and rec.state == "recording":
                rec.stop(reason)
        self.renders.stop_session(sid)

    def _render(self, live, images: bool):
        """(the session's drawing render process or None, why there are no images or None)."""
        if not images or live.scene.camera is None:
            return None, None if not images else f"scene {live.scene_id!r} declares no [camera]"
        proc = self.renders.wait_ready(live)
        return proc, None if proc is not None else self.renders.why_no_image(live)

    def list(self, sid: str) -> list[dict]:
        """The session's recordings, oldest first (those on disk from an earlier run too)."""
        folder = self.root / _safe(sid)
        ids = sorted({p.stem for p in folder.glob("*.mcap")} | {r for s, r in self._recorders if s == sid})
        out = []
        for rid in ids:
            try:
                out.append(self.info(sid, rid))
            except RecordingProblem:
                pass  # deleted meanwhile
        return out

    def info(self, sid: str, rid: str) -> dict:
        rec = self._recorders.get((sid, rid))
        if rec is not None:
            return self._info(rec)
        path, side = self._paths(sid, rid)
        if not path.is_file():
            known = [r["id"] for r in self.list(sid)] if (self.root / _safe(sid)).is_dir() else []
            raise RecordingProblem(404, f"unknown recording {rid!r} of session {sid!r}", "rid",
                                   known or "the id of a recording (GET /api/sessions/{id}/recordings); none yet")
        try:
            info = json.loads(side.read_text())
        except (OSError, ValueError):
            info = {"id": rid, "start": None, "duration": None, "state": "stopped", "reason": None}
        if info.get("state") == "recording":  # no recorder of this server: the server stopped during it
            info.update(state="interrupted", reason="the server stopped during the recording; the file holds the "
                        "data up to its last flush (at most about 1 s before), without the input log")
        info["size"] = path.stat().st_size
        return info

    def path(self, sid: str, rid: str) -> tuple[Path, Recorder | None]:
        """The file of a recording, and its recorder while it records (then read only what it has sealed)."""
        self.info(sid, rid)
        rec = self._recorders.get((sid, rid))
        return self._paths(sid, rid)[0], rec if rec is not None and rec.state == "recording" else None

    def delete(self, sid: str, rid: str) -> None:
        """Delete a recording (one being recorded is stopped first)."""
        self.info(sid, rid)
        rec = self._recorders.pop((sid, rid), None)
        if rec is not None:
            rec.stop("the recording was deleted")
        for p in self._paths(sid, rid):
            p.unlink(missing_ok=True)

    # ------------------------------------------------------------------ room
    def total_bytes(self) -> int:
        if not self.root.is_dir():
            return 0
        return sum(p.stat().st_size for p in self.root.glob("*/*.mcap") if p.is_file())

    def _no_room(self) -> str | None:
        """Why there is no room for more recording data (None: there is)."""
        total = self.total_bytes()
        if total >= self.max_total_bytes:
            return (f"the recordings folder holds {total / MiB:.1f} MiB, its cap is {self.max_total_bytes / MiB:g} "
                    "MiB (serve --recordings-max-mb); delete recordings with "
                    "DELETE /api/sessions/{id}/recordings/{rid}")
        probe = self.root if self.root.is_dir() else next((p for p in self.root.parents if p.is_dir()), Path("/"))
        free = shutil.disk_usage(probe).free
        if free < self.reserve_bytes:
            return (f"the disk of the recordings folder has {free / MiB:.1f} MiB free, less than the "
                    f"{self.reserve_bytes / MiB:g} MiB kept free")
        return None

    # ------------------------------------------------------------------ details
    def _active(self, sid: str) -> str | None:
        return next((r for (s, r), rec in self._recorders.items() if s == sid and rec.state == "recording"), None)

    def _paths(self, sid: str, rid: str) -> tuple[Path, Path]:
        folder = self.root / _safe(sid)
        return folder / f"{_safe(rid)}.mcap", folder / f"{_safe(rid)}.json"

    def _metadata(self, live, rid: str) -> dict:
        entry = CATALOG.entry(live.base.id)
        try:
            text = entry.path.read_text(encoding="utf-8")
        except OSError as exc:
            text = f"(the scene file {entry.path} could not be read: {exc.strerror})"
        return {"session_id": live.id, "recording_id": rid, "scene_file_name": entry.path.name, "scene_file": text,
                "overrides": live.overrides}

    def _info(self, rec: Recorder) -> dict:
        return {"id": rec.rid, "session": rec.sid, "scene": rec.scene_id, **rec.info(),
                "images_unavailable": rec.no_images}

    def _write_sidecar(self, rec: Recorder) -> None:
        try:
            self._paths(rec.sid, rec.rid)[1].write_text(json.dumps(self._info(rec)))
        except OSError:
            pass  # a full disk: the listing then reads the file itself

    def _ended(self, rec: Recorder) -> None:
        self._write_sidecar(rec)


def _safe(name: str) -> str:
    """A path component of ours (ids are made here; this keeps any other out of the folder)."""
    if not name or "/" in name or "\\" in name or name in (".", "..") or "\x00" in name:
        raise RecordingProblem(404, f"unknown recording or session {name!r}", "rid", None)
    return name
