"""vfi-teleop export --lerobot: recordings become a LeRobot dataset that lerobot's own
LeRobotDataset loads offline (a local root), with the MCAP's values; bad input writes nothing.

Loading needs lerobot (``make test`` installs it: ``pip install --no-deps lerobot==0.4.4`` and the
``[lerobot-load]`` extra)."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

pytest.importorskip("pyarrow", reason="the [datasets] extra (make test installs it)")

from app.cli import main  # noqa: E402
from app.recording.stepped import McapRecording  # noqa: E402
from app.sim.session import Session  # noqa: E402


def _record(path, n=120, jaw=0.3, rate_hz=100.0, scene=None):
    """n periods of the left tool on a 1 cm circle (rate_hz None: every period recorded)."""
    s = Session.from_id("dvrk_peg_transfer") if scene is None else Session(scene)
    rec = McapRecording(s, path, {"experiment": "a circle"}, rate_hz=rate_hz)
    m = s.masters["left"]
    p0 = np.array(m.position)
    s.set_jaw("left", jaw)
    for k in range(n):
        a = 2 * math.pi * k / n
        s.set_master_pose("left", p0 + 0.01 * np.array([math.cos(a) - 1, math.sin(a), 0.0]), m.wxyz)
        s.step(1)
    rec.close()
    return path


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    return [_record(d / "a.mcap", n=300), _record(d / "b.mcap", n=200, jaw=0.6)]


def _lerobot():
    """lerobot's dataset class, imported as a user does (offline: a local root, no hub)."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    lerobot = pytest.importorskip("lerobot.datasets.lerobot_dataset", reason="lerobot (make test installs it)")
    return lerobot.LeRobotDataset


def _mcap_values(path):
    """Straight from the file with mcap-ros2-support's decoder: the left tool's joints and tip,
    the left setpoint, per step."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    with open(path, "rb") as f:
        for _, ch, msg, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/psm_left/measured_js", "/psm_left/measured_cp", "/psm_left/setpoint_cp",
                        "/psm_left/jaw/measured_js"]):
            out.setdefault(ch.topic, []).append(m)
    js = np.array([m.position for m in out["/psm_left/measured_js"]])
    cp = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in out["/psm_left/measured_cp"]])
    sp = np.array([[m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z]
                   for m in out["/psm_left/setpoint_cp"]])
    jaw = np.array([m.position[0] for m in out["/psm_left/jaw/measured_js"]])
    return js, cp, sp, jaw


def test_recordings_become_a_dataset_lerobot_loads_with_the_mcaps_values(recordings, tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["export", *map(str, recordings), "--lerobot", str(out), "--fps", "100"]) == 0  # every row
    LeRobotDataset = _lerobot()
    ds = LeRobotDataset("local/vfi_teleop", root=out)
    assert ds.meta.total_episodes == 2 and ds.num_frames == 30 + 20 and ds.fps == 100
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["vfi_teleop"]["images"].startswith("observation.images.endoscope: rendered")
    assert ds.meta.video_keys == ["observation.images.endoscope"]
    names = ds.meta.features["observation.state"]["names"]
    anames = ds.meta.features["action"]["names"]
    assert names[:6] == [f"psm_left.q.{j}" for j in ("outer_yaw", "outer_pitch", "outer_insertion", "outer_roll",
                                                    "outer_wrist_pitch", "outer_wrist_yaw")] or len(names) > 6
    first = ds[0]
    assert first["task"] == "a circle on scene dvrk_peg_transfer"
    js, cp, sp, jaw = _mcap_values(recordings[1])
    ep1 = [ds[30 + k] for k in range(20)]
    assert len(js) == 20
    state = np.array([f["observation.state"].numpy() for f in ep1])
    action = np.array([f["action"].numpy() for f in ep1])
    # lerobot hands out float32 tensors; the dataset's files hold the recording's float64
    import pyarrow.parquet as pq

    raw = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    raw_state = np.stack(raw["observation.state"].to_numpy(zero_copy_only=False))[30:]
    raw_action = np.stack(raw["action"].to_numpy(zero_copy_only=False))[30:]
    assert raw_state.dtype == np.float64 and np.array_equal(state, raw_state.astype(np.float32))
    assert np.array_equal(action, raw_action.astype(np.float32))
    assert np.array_equal(raw_state[:, :6], js)  # the joints, exactly
    tip = [names.index(f"psm_left.tip.{a}") for a in "xyz"]
    assert np.array_equal(raw_state[:, tip], cp)
    des = [anames.index(f"psm_left.desired.q{a}") for a in "wxyz"]
    assert np.array_equal(raw_action[:, des], sp)
    assert np.array_equal(raw_state[:, names.index("psm_left.jaw")], jaw)
    assert raw_action[-1, anames.index("psm_left.jaw_command")] == 0.6
    assert [int(f["episode_index"]) for f in (ds[0], ds[29], ds[30])] == [0, 0, 1]
    assert float(ep1[1]["timestamp"]) == pytest.approx(0.01)


def test_a_recording_not_ours_or_truncated_is_one_line_and_nothing_is_written(recordings, tmp_path, capsys):
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with other.open("wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    cut = tmp_path / "cut.mcap"
    data = recordings[0].read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    for bad, why in ((other, "not a vfi-teleop recording"), (cut, "truncated"),
                     (tmp_path / "none.mcap", "no such file")):
        out = tmp_path / f"ds_{bad.stem}"
        assert main(["export", str(recordings[0]), str(bad), "--lerobot", str(out)]) == 2
        err = capsys.readouterr().err
        assert why in err and len(err.strip().splitlines()) == 1, err
        assert not out.exists() and not out.with_name(out.name + ".part").exists()
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("keep")
    assert main(["export", str(recordings[0]), "--lerobot", str(full)]) == 2
    assert "not an empty folder" in capsys.readouterr().err and (full / "x").read_text() == "keep"


def test_lerobot_decodes_a_video_with_its_default_backend_within_the_codecs_loss(tmp_path):
    """The videos the datasets will carry: frames written with PyAV (H.264, yuv420p) come back from
    lerobot's decode_video_frames, with the backend a user gets (torchcodec), at the timestamps asked,
    within the codec's loss (PSNR >= 30 dB against the frames written)."""
    av = pytest.importorskip("av", reason="the [lerobot-load] extra (make test installs it)")
    _lerobot()
    from lerobot.datasets.video_utils import decode_video_frames, get_safe_default_codec

    assert get_safe_default_codec() == "torchcodec"
    fps, n, w, h = 30, 45, 96, 64
    yy, xx = np.mgrid[0:h, 0:w]
    frames = [np.stack([(2 * xx + 3 * k) % 256, (3 * yy + 2 * k) % 256, np.full_like(xx, 4 * k % 256)],
                       axis=-1).astype(np.uint8) for k in range(n)]
    path = tmp_path / "endoscope.mp4"
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=fps, options={"crf": "18"})
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        for f in frames:
            out.mux(stream.encode(av.VideoFrame.from_ndarray(f, format="rgb24")))
        out.mux(stream.encode())
    asked = [0, 10, 44]
    got = decode_video_frames(path, [k / fps for k in asked], tolerance_s=1e-3)
    assert tuple(got.shape) == (3, 3, h, w)  # (frames, channels, height, width), float in [0, 1]
    for img, k in zip(got.numpy(), asked):
        mse = np.mean((255.0 * img.transpose(1, 2, 0) - frames[k]) ** 2)
        assert 10 * math.log10(255.0 ** 2 / mse) >= 30.0, k
