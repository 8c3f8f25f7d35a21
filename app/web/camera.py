"""The endoscope image of a live session, as JPEG (``GET /api/sessions/{id}/camera.jpg``), and as a
stream of them (``GET /api/sessions/{id}/camera.mjpeg?fps=N``).

A renderer (``app.render``: its GL context and the scene's geometry, built in about a second) is
kept per session, for the scene its loop runs now, in a small LRU (``MAX_RENDERERS``): the least
recently asked is closed when another is needed, and a session's is rebuilt after a scene switch.
A scene without a ``[camera]`` gives 404, a machine that cannot render 503 with the one line saying
what to install; the session runs on either way.

The stream is ``multipart/x-mixed-replace`` (what browsers show in an ``<img>``, and what
mjpeg clients read): one JPEG part per frame, rendered on demand in a worker thread at ``fps``
frames a second of the session's state then (``MAX_FPS`` at most; a frame that takes longer than
the period delays the next, never a burst after it). At most ``MAX_STREAMS`` streams at once
(each renders in the server's threads): one more gets 503. Every error is known before the first
byte (the first frame is rendered first), so it is a JSON error; the stream ends after ``count``
frames, when the session closes or when its loop is down.
"""

from __future__ import annotations

import asyncio
import io
import threading
from collections import OrderedDict
from collections.abc import AsyncIterator, Callable

from fastapi.concurrency import run_in_threadpool
from PIL import Image

from ..render.gl import RendererUnavailable
from ..render.intrinsics import CameraInfo
from ..render.renderer import Renderer
from ..runtime import LoopUnavailable
from .errors import ApiError

MAX_RENDERERS = 4
JPEG_QUALITY = 90
EYES = ("left", "right")
MAX_FPS = 30.0  # frames a second of a stream, at most (and its default)
MAX_STREAMS = 4  # streams at once, server-wide
BOUNDARY = "frame"


class SessionCameras:
    """Renderers by session id (module docstring)."""

    def __init__(self, size: int = MAX_RENDERERS):
        self.size = size
        self._renderers: OrderedDict[str, tuple[object, Renderer]] = OrderedDict()
        self._lock = threading.Lock()
        self.unavailable: str | None = None  # why this machine cannot render, once known
        self._streams = 0  # streams running

    def renderer(self, live) -> Renderer:
        """The session's renderer for its loop's rig now (ApiError 404 without a camera, 503 without GL)."""
        rig = live.loop.rig
        if rig.scene.camera is None:
            raise ApiError(404, f"scene {rig.scene.id!r} declares no [camera]: no endoscope images", "camera")
        if self.unavailable is not None:
            raise ApiError(503, self.unavailable, "camera")
        with self._lock:
            held = self._renderers.pop(live.id, None)
            if held is not None and held[0] is not rig:
                held[1].close()
                held = None
            if held is None:
                try:
                    held = (rig, Renderer(rig))
                except RendererUnavailable as exc:
                    self.unavailable = str(exc)
                    raise ApiError(503, self.unavailable, "camera") from None
            self._renderers[live.id] = held
            while len(self._renderers) > self.size:
                self._renderers.popitem(last=False)[1][1].close()
            return held[1]

    def jpeg(self, live, eye: str = "left") -> tuple[bytes, CameraInfo]:
        """The session's endoscope image now (``eye``: left, or right of a stereo camera) as JPEG, and
        that eye's CameraInfo."""
        if eye not in EYES:
            raise ApiError(422, f"eye: {eye!r} is not an eye", "eye", list(EYES))
        r = self.renderer(live)
        if eye == "right" and len(r.infos) < 2:
            raise ApiError(422, "eye: 'right' needs a stereo camera (the scene's camera declares no baseline)",
                           "eye", ["left"])
        k = EYES.index(eye)
        image = r.render(live.state())[k]
        out = io.BytesIO()
        Image.fromarray(image).save(out, "JPEG", quality=JPEG_QUALITY)
        return out.getvalue(), r.infos[k]

    def stream(self, live, eye: str, fps: float, alive: Callable[[], bool], count: int | None = None
               ) -> AsyncIterator[bytes]:
        """The multipart parts of the session's images at ``fps`` (in (0, MAX_FPS]; module docstring) while
        ``alive()``, ``count`` of them or without end; ApiError (422 for a bad eye, 404, 503) before any part."""
        if self._streams >= MAX_STREAMS:
            raise ApiError(503, f"camera.mjpeg: {MAX_STREAMS} image streams run already (at most {MAX_STREAMS}); "
                           "close one, or ask camera.jpg", "camera")
        first, _ = self.jpeg(live, eye)
        return self._parts(live, eye, 1.0 / fps, alive, count, first)

    async def _parts(self, live, eye: str, period: float, alive, count: int | None, image: bytes
                     ) -> AsyncIterator[bytes]:
        """The stream's slot is taken here, where ``finally`` gives it back (a response never started
        runs no generator: nothing to give back); one more than the bound, started meanwhile, ends at once."""
        with self._lock:
            if self._streams >= MAX_STREAMS:
                return
            self._streams += 1
        try:
            loop = asyncio.get_running_loop()
            due, n = loop.time(), 0
            while True:
                yield (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(image)}\r\n\r\n"
                       .encode() + image + b"\r\n")
                n += 1
                if count is not None and n >= count:
                    return
                due = max(due + period, loop.time())  # a slow frame delays the next: no burst after it
                await asyncio.sleep(max(0.0, due - loop.time()))
                if not alive():
                    return
                try:
                    image, _ = await run_in_threadpool(self.jpeg, live, eye)
                except (ApiError, LoopUnavailable):
                    return
        finally:
            with self._lock:
                self._streams -= 1

    def close(self) -> None:
        with self._lock:
            for _, r in self._renderers.values():
                r.close()
            self._renderers.clear()
