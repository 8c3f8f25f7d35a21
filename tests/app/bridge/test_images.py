"""The bridge's image publisher (``app.bridge.images``) on a transport that keeps what it is given, and
the ROS 2 bytes of its two messages read back by rosbags (an independent CDR reader)."""

from __future__ import annotations

import io
import math
import threading

import numpy as np
import pytest

from app.bridge import images, ros2_msgs
from app.bridge.images import FORMAT, ImagePublisher, check_rate, image_topics
from app.recording import msgdef
from app.render.intrinsics import camera_info
from app.runtime import ThreadLoop
from app.sim.session import Session
from tests.polling import wait_for

pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")


class Kept:
    """A transport's publishing side: every message as (topic, values); reset closes the publishers."""

    name = "kept"

    def __init__(self):
        self.sent: list[tuple[str, tuple]] = []
        self.opened: list[tuple[str, str]] = []
        self.closed = False

    def publisher(self, topic, kind, latch=False):
        self.opened.append((topic, kind))
        me = len(self.opened)

        def publish(*values):
            if self.closed and me <= self._reset_at:
                raise RuntimeError("publisher closed")
            self.sent.append((topic, values))
        return publish

    _reset_at = 0

    def reset(self):
        self.closed, self._reset_at = True, len(self.opened)

    def now_ns(self):
        return 1_700_000_000_123_456_789


@pytest.fixture(scope="module")
def loop():
    rt = ThreadLoop(Session.from_id("dvrk_peg_transfer")).start()
    rt.pause()
    yield rt
    rt.stop()


def _running(pub):
    stop = threading.Event()
    t = threading.Thread(target=pub.run, args=(stop,), daemon=True)
    t.start()
    return stop, t


def test_images_and_camera_info_of_the_latest_snapshot(loop):
    from PIL import Image

    from app.render.renderer import Renderer

    t = Kept()
    pub = ImagePublisher(t, lambda: loop, rate=20.0, say=lambda _: None)
    stop, th = _running(pub)
    try:
        assert wait_for(lambda: pub.published >= 3, timeout=60.0)
    finally:
        stop.set()
        th.join(10.0)
    assert t.opened == [("/endoscope/left/image_raw/compressed", "compressed_image"),
                        ("/endoscope/left/camera_info", "camera_info")]
    imgs = [v for topic, v in t.sent if topic.endswith("compressed")]
    infos = [v for topic, v in t.sent if topic.endswith("camera_info")]
    assert len(imgs) == len(infos) >= 3
    stamp, frame, fmt, data = imgs[0]
    assert (stamp, frame, fmt) == (t.now_ns(), "endoscope_left", FORMAT)
    got = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), float)
    r = Renderer(loop.rig)
    try:
        (want,) = r.render(loop.snapshot())
    finally:
        r.close()
    assert got.shape == (480, 640, 3)
    assert 10 * math.log10(255.0 ** 2 / np.mean((got - want) ** 2)) >= 30.0
    cam = loop.scene.camera
    assert infos[0] == (t.now_ns(), "endoscope_left", camera_info(cam.fov, cam.resolution))


def test_a_reset_of_the_transport_and_a_new_loop_open_the_topics_again(loop):
    t, current = Kept(), [loop]
    pub = ImagePublisher(t, lambda: current[0], rate=20.0, ns="jhu_daVinci", say=lambda _: None)
    stop, th = _running(pub)
    try:
        assert wait_for(lambda: pub.published >= 1, timeout=60.0)
        t.reset()  # a reset under the publisher (the bridge re-attaching): its next send fails, it opens again
        assert wait_for(lambda: len(t.opened) == 4, timeout=60.0)
        n = len(t.sent)
        assert wait_for(lambda: len(t.sent) > n, timeout=60.0)
        current[0] = None  # the bridge detached
        t.reset()
        n = pub.published
        assert not wait_for(lambda: pub.published > n + 1, timeout=0.5)
        current[0] = loop  # attached again
        assert wait_for(lambda: pub.published > n + 1, timeout=60.0)
    finally:
        stop.set()
        th.join(10.0)
    assert [x for x, _ in t.opened] == ["/jhu_daVinci/left/image_raw/compressed", "/jhu_daVinci/left/camera_info"] * 3


def test_no_camera_no_gl_and_rate_zero_are_said_and_publish_nothing(loop, monkeypatch):
    from app.render import renderer
    from app.render.gl import RendererUnavailable

    said: list[str] = []
    t = Kept()
    ImagePublisher(t, lambda: loop, rate=0.0, say=said.append).run(threading.Event())  # off: returns at once
    assert t.opened == [] and said == []
    infant = ThreadLoop(Session.from_id("infant_peg_transfer")).start()
    try:
        pub = ImagePublisher(t, lambda: infant, rate=20.0, say=said.append)
        stop, th = _running(pub)
        assert wait_for(lambda: said, timeout=10.0)
        stop.set()
        th.join(10.0)
    finally:
        infant.stop()
    assert said == ["scene 'infant_peg_transfer' declares no [camera]: no image topics"] and t.opened == []

    def unavailable(rig):
        raise RendererUnavailable("rendering needs EGL: apt-get install libegl1")
    monkeypatch.setattr(renderer, "Renderer", unavailable)
    said.clear()
    pub = ImagePublisher(t, lambda: loop, rate=20.0, say=said.append)
    stop, th = _running(pub)
    assert wait_for(lambda: said, timeout=10.0)
    stop.set()
    th.join(10.0)
    assert said == ["no image topics: rendering needs EGL: apt-get install libegl1"] and t.opened == []


@pytest.mark.parametrize("rate", [-1.0, 60.5, math.inf, math.nan])
def test_a_bad_image_rate_is_one_line_naming_the_option(rate):
    with pytest.raises(ValueError, match=r"^--image-rate: .* allowed: 0 \(off\) to 60 Hz$"):
        check_rate(rate)
    assert check_rate(0.0) == 0.0 and check_rate(images.MAX_RATE) == images.MAX_RATE


def test_stereo_names_both_eyes():
    assert image_topics("endoscope", 2) == [
        ("/endoscope/left/image_raw/compressed", "/endoscope/left/camera_info", "endoscope_left"),
        ("/endoscope/right/image_raw/compressed", "/endoscope/right/camera_info", "endoscope_right")]


def test_the_ros2_bytes_read_back_with_rosbags_and_the_hashes_are_ros2s():
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    for name in ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/CameraInfo"):
        assert msgdef.type_hash(name) == ts.hash_rihs01(name)
    data = bytes(range(256)) * 3 + b"\x01"  # an odd length: the CDR's padding after it
    m = ts.deserialize_cdr(ros2_msgs.compressed_image(12_000_000_345, "endoscope_left", FORMAT, data),
                           "sensor_msgs/msg/CompressedImage")
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (12, 345, "endoscope_left")
    assert m.format == FORMAT and bytes(m.data) == data
    info = camera_info(1.0, (640, 480), baseline=0.005)
    m = ts.deserialize_cdr(ros2_msgs.camera_info(7, "endoscope_right", info), "sensor_msgs/msg/CameraInfo")
    assert (m.width, m.height, m.distortion_model, m.header.frame_id) == (640, 480, "plumb_bob", "endoscope_right")
    for mine, theirs in ((info.K, m.k), (info.D, m.d), (info.R, m.r), (info.P, m.p)):
        assert np.array_equal(np.asarray(mine), theirs)
    assert m.p[3] == pytest.approx(-info.K[0] * 0.005)
