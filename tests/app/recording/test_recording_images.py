"""Endoscope images in recordings: read back by the ``mcap`` library and mcap-ros2-support (channels,
schemas, stamps on the control clock, one image per 1/30 s, JPEGs of the camera's resolution,
CameraInfo's K from the field of view), replayed, and re-rendered by ``replay --check`` (passes on a
faithful file, fails on an altered image)."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from app.cli import main
from app.recording.check import IMAGE_PSNR_DB, check_recording
from app.recording.images import image_topic, info_topic
from app.recording.replay import RecordedRun
from app.recording.stepped import McapRecording
from app.sim.scene import load_scene
from app.sim.session import Session

pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")

from app.render.process import decode_jpeg  # noqa: E402
from app.render.renderer import Renderer  # noqa: E402

STEPS = 1000  # 1 s at 1 kHz
RATE = 30.0


class PatchedRenderer:
    """A renderer whose image of one period has a white square painted over a tenth of it."""

    def __init__(self, renderer: Renderer, session: Session, step: int):
        self.renderer, self.session, self.step, self.infos = renderer, session, step, renderer.infos

    def render(self, snap):
        eyes = [e.copy() for e in self.renderer.render(snap)]
        if self.session.steps == self.step:
            eyes[0][100:260, 200:400] = 255
        return eyes


def _record(path: Path, patch_step: int | None = None) -> Path:
    """A second of the dVRK scene, its left master moving, recorded with its images."""
    s = Session(load_scene("dvrk_peg_transfer"))
    r = Renderer(s.rig)
    rec = McapRecording(s, path, renderer=r if patch_step is None else PatchedRenderer(r, s, patch_step))
    m = s.masters["left"]
    for i in range(20):
        s.set_master_pose("left", np.add(m.position, [1e-3, 0.0, -5e-4]), m.wxyz)
        s.step(STEPS // 20)
    rec.close()
    r.close()
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    return _record(tmp_path_factory.mktemp("images") / "run.mcap")


def _messages(path: Path) -> dict[str, list]:
    out = defaultdict(list)
    with path.open("rb") as f:
        for schema, channel, message, decoded in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages(topics=[image_topic(0), info_topic(0)]):
            out[channel.topic].append((schema, channel, message, decoded))
    return out


def test_images_and_camera_info_are_read_back_by_the_mcap_library(recording):
    got = _messages(recording)
    images, infos = got[image_topic(0)], got[info_topic(0)]
    assert image_topic(0) == "/endoscope/left/image_raw/compressed"
    schema, channel, _, _ = images[0]
    assert (schema.name, schema.encoding, channel.message_encoding) == ("sensor_msgs/msg/CompressedImage", "ros2msg",
                                                                        "cdr")
    assert infos[0][0].name == "sensor_msgs/msg/CameraInfo"
    # one image at the first period of each 1/30 s of simulated time: duration x rate within one
    assert abs(len(images) - STEPS / 1000.0 * RATE) <= 1
    assert len(infos) == len(images)
    dt = load_scene("dvrk_peg_transfer").controller.dt
    stamps = []
    for (_, _, msg, img), (_, _, imsg, info) in zip(images, infos):
        ns = img.header.stamp.sec * 1_000_000_000 + img.header.stamp.nanosec
        assert ns == msg.log_time == msg.publish_time == round(msg.sequence * dt * 1e9)  # the period's time
        assert (imsg.sequence, info.header.stamp.sec, info.header.stamp.nanosec) == \
            (msg.sequence, img.header.stamp.sec, img.header.stamp.nanosec)
        assert img.format == "jpeg" and img.header.frame_id == "endoscope_left_optical_frame"
        assert decode_jpeg(bytes(img.data)).shape == (480, 640, 3)
        stamps.append(ns)
    assert np.all(np.diff(stamps) > 0)
    # each image's period is the first of its 1/30 s interval: floor(step dt 30) changes there
    steps = [m.sequence for _, _, m, _ in images]
    interval = [math.floor(k * dt * RATE + 1e-9) for k in steps]
    assert interval == list(range(interval[0], interval[0] + len(steps)))
    assert all(math.floor((k - 1) * dt * RATE + 1e-9) == i - 1 for k, i in zip(steps, interval))


def test_the_file_is_in_step_order_each_image_after_its_periods_row(recording):
    with recording.open("rb") as f:
        seqs = [(m.sequence, m.log_time) for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert seqs == sorted(seqs)


def test_camera_info_k_is_fx_of_the_vertical_field_of_view(recording):
    cam = load_scene("dvrk_peg_transfer").camera
    w, h = cam.resolution
    f = 0.5 * h / math.tan(0.5 * cam.fov)
    info = _messages(recording)[info_topic(0)][0][3]
    assert (info.width, info.height, info.distortion_model) == (w, h, "plumb_bob")
    assert np.allclose(info.k, [f, 0, (w - 1) / 2, 0, f, (h - 1) / 2, 0, 0, 1], rtol=1e-12, atol=0)
    assert list(info.d) == [0.0] * 5 and list(info.r) == [1, 0, 0, 0, 1, 0, 0, 0, 1]
    assert list(info.p) == [f, 0, (w - 1) / 2, 0, 0, f, (h - 1) / 2, 0, 0, 0, 1, 0]


def test_replay_keeps_the_images_by_their_periods(recording):
    run = RecordedRun(recording)
    images = _messages(recording)[image_topic(0)]
    assert run.image_steps == [m.sequence for _, _, m, _ in images]
    dt = run.dt
    k = 7
    step = images[k][2].sequence
    assert run.image_at(step * dt) == bytes(images[k][3].data)
    assert run.image_at((images[k + 1][2].sequence - 1) * dt) == bytes(images[k][3].data)  # held until the next
    assert run.image_at(run.times[0] - 1.0) is None


def test_replay_check_passes_on_a_fresh_recording_with_images(recording, capsys):
    result = check_recording(recording)
    assert result.ok, result.difference
    assert result.images == len(_messages(recording)[image_topic(0)])
    assert result.min_psnr >= IMAGE_PSNR_DB
    assert main(["replay", str(recording), "--check"]) == 0
    assert "images re-rendered" in capsys.readouterr().out


def test_replay_check_fails_on_an_altered_image(tmp_path, capsys):
    dt = load_scene("dvrk_peg_transfer").controller.dt
    step = next(k for k in range(400, STEPS) if math.floor(k * dt * RATE + 1e-9) != math.floor((k - 1) * dt * RATE
                                                                                               + 1e-9))
    path = _record(tmp_path / "altered.mcap", patch_step=step)
    result = check_recording(path)
    assert not result.ok
    assert f"the image of step {step}" in result.difference and "dB PSNR" in result.difference
    assert main(["replay", str(path), "--check"]) == 1
    assert f"step {step}" in capsys.readouterr().out
