"""The endoscope's images on ROS: ``image_raw/compressed`` and ``camera_info`` per eye, as the dVRK's
video pipeline names them.

The dVRK's stereo video (jhu-dvrk/dvrk_video: gscam, one node per eye, in the namespace
``<rig>/left`` and ``<rig>/right``) publishes ``/<rig>/left/image_raw`` with image_transport's
``/<rig>/left/image_raw/compressed`` beside it and ``/<rig>/left/camera_info``; the rig's name is a
site's (``jhu_daVinci`` at JHU). Here the rig is ``--image-ns`` (default ``endoscope``) and only
the compressed image is sent (what a remote or recorded pipeline carries):

    /endoscope/left/image_raw/compressed   sensor_msgs/CompressedImage   JPEG, format "rgb8; jpeg compressed bgr8"
    /endoscope/left/camera_info            sensor_msgs/CameraInfo        K, D, R, P of ``render.intrinsics``
    /endoscope/right/...                   the same, for a stereo camera (one with a baseline)

frame_id ``<rig>_left`` / ``<rig>_right`` (the eye's optical frame, OpenCV axes), header stamps the
transport's clock as the bridge's other topics. Images are rendered (``app.render``, a renderer of
the publisher's own) from the session's latest snapshot at ``rate`` Hz (at most ``MAX_RATE``), in a
thread of their own: the bridge's row loop never waits for one. A scene without a camera, or a
machine that cannot render, is said in one line; the bridge runs on without images.
"""

from __future__ import annotations

import io
import math
import threading
import time
from collections.abc import Callable

from PIL import Image

DEFAULT_RATE = 30.0  # Hz
MAX_RATE = 60.0  # Hz
DEFAULT_NS = "endoscope"
EYES = ("left", "right")
FORMAT = "rgb8; jpeg compressed bgr8"  # what image_transport's compressed publisher writes for rgb8 images
JPEG_QUALITY = 90


def check_rate(rate: float) -> float:
    """``rate`` if it is an image rate (0 = off); ValueError naming --image-rate otherwise."""
    if not (math.isfinite(rate) and 0.0 <= rate <= MAX_RATE):
        raise ValueError(f"--image-rate: {rate!r} is not an image rate; allowed: 0 (off) to {MAX_RATE:g} Hz")
    return rate


def image_topics(ns: str, eyes: int) -> list[tuple[str, str, str]]:
    """Per eye (left first, ``eyes`` of them): (image topic, camera_info topic, frame_id)."""
    return [(f"/{ns}/{eye}/image_raw/compressed", f"/{ns}/{eye}/camera_info", f"{ns}_{eye}") for eye in EYES[:eyes]]


def jpeg(image) -> bytes:
    out = io.BytesIO()
    Image.fromarray(image).save(out, "JPEG", quality=JPEG_QUALITY)
    return out.getvalue()


class ImagePublisher:
    """The images of the loop ``current()`` returns (the bridge's, None while detached) on ``transport``."""

    def __init__(self, transport, current: Callable[[], object | None], rate: float = DEFAULT_RATE,
                 ns: str = DEFAULT_NS, say: Callable[[str], None] = print):
        self.transport, self.current, self.rate, self.ns, self.say = transport, current, check_rate(rate), ns, say
        self.published = 0  # images (per eye) sent
        self._loop = None  # the loop the publishers and the renderer are of
        self._renderer = None
        self._failing = False  # the last render failed (said once)
        self._pubs: list = []  # per eye: (image publisher, camera_info publisher, frame_id)

    def run(self, stop: threading.Event) -> None:
        """Publish until ``stop`` is set (``rate`` 0: nothing)."""
        if self.rate <= 0.0:
            return
        period, due = 1.0 / self.rate, time.monotonic()
        try:
            while not stop.is_set():
                loop = self.current()
                if loop is not self._loop:
                    self._open(loop)
                if self._pubs:
                    self._publish(loop)
                due = max(due + period, time.monotonic())  # a slow image delays the next: no burst after it
                stop.wait(max(0.0, due - time.monotonic()))
        finally:
            self._close_renderer()

    def _open(self, loop) -> None:
        """Publishers and a renderer for ``loop`` (after the bridge attached it: its reset closed the old ones)."""
        from ..render.gl import RendererUnavailable

        self._close_renderer()
        self._loop, self._pubs = loop, []
        if loop is None:
            return
        if loop.scene.camera is None:
            self.say(f"scene {loop.scene.id!r} declares no [camera]: no image topics")
            return
        try:
            from ..render.renderer import Renderer

            self._renderer = Renderer(loop.rig)
        except RendererUnavailable as exc:
            self.say(f"no image topics: {exc}")
            return
        t = self.transport
        self._pubs = [(t.publisher(img, "compressed_image"), t.publisher(info, "camera_info"), frame)
                      for img, info, frame in image_topics(self.ns, len(self._renderer.infos))]

    def _publish(self, loop) -> None:
        try:
            images = self._renderer.render(loop.snapshot())
        except Exception as exc:  # noqa: BLE001 - a loop restarting or gone: said once, tried again next period
            if not self._failing:
                self.say(f"no images for now: {type(exc).__name__}: {exc}")
            self._failing = True
            return
        self._failing = False
        stamp = self.transport.now_ns()
        for (image_pub, info_pub, frame), image, info in zip(self._pubs, images, self._renderer.infos):
            try:
                image_pub(stamp, frame, FORMAT, jpeg(image))
                info_pub(stamp, frame, info)
            except Exception:  # noqa: BLE001 - the bridge's reset closed the publishers: open them again
                self._loop = None
                return
            self.published += 1

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
