"""export --lerobot with the endoscope videos: lerobot 0.4.4's LeRobotDataset loads the dataset
with delta_timestamps for action chunks, its decoded frames are the renderer's images of the
frames' rows within the codec's loss, --fps picks the last row at or before each frame's time,
and bad --fps is one line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("pyarrow", reason="the [datasets] extra (make test installs it)")
pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")
pytest.importorskip("av", reason="the [lerobot-load] extra (make test installs it)")

from app.cli import main  # noqa: E402
from app.learn.features import columns  # noqa: E402
from app.learn.images import Endoscope  # noqa: E402
from app.learn.lerobot_export import export_lerobot  # noqa: E402
from app.recording.replay import RecordedRun  # noqa: E402
from app.sim.session import Session  # noqa: E402

from .test_lerobot_export import _lerobot, _record  # noqa: E402

FPS, SIZE, CHUNK = 30, (160, 120), 10
KEY = "observation.images.endoscope"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("video")
    recs = [_record(d / "a.mcap", 700, rate_hz=None), _record(d / "b.mcap", 400, 0.6, rate_hz=None)]
    return recs, export_lerobot(recs, d / "ds", image_size=SIZE)


def _psnr(a, b) -> float:
    mse = np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)
    return math.inf if mse == 0 else 10 * math.log10(255.0 ** 2 / mse)


def _rows_by_brute_force(run, fps):
    """Per frame k: the last row whose time from the first is <= k / fps (a loop, not searchsorted)."""
    t = run.times - run.times[0]
    out, k = [], 0
    while k / fps <= t[-1] + 1e-9:
        out.append(max(j for j in range(len(t)) if t[j] <= k / fps + 1e-9))
        k += 1
    return out


def test_lerobot_loads_action_chunks_and_decodes_the_rendered_frames(dataset):
    recs, out = dataset
    ds = _lerobot()("local/vfi_teleop", root=out,
                                   delta_timestamps={"action": [k / FPS for k in range(CHUNK)]})
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["fps"] == FPS and info["features"][KEY]["info"]["video.codec"] == "h264"
    assert ds.meta.video_keys == [KEY] and ds.num_frames == 21 + 12  # 0.7 s and 0.4 s at 30 fps, from t = 0
    run = RecordedRun(recs[0], max_rate_hz=math.inf)
    rows = _rows_by_brute_force(run, FPS)
    _, acols = columns(run.layout, run.rig, run.scene)
    actions = run.rows[rows][:, [k for _, k in acols]]
    cam = Endoscope(run.rig, image_size=SIZE)
    for i in (0, 7, 15, 20):
        item = ds[i]
        assert float(item["timestamp"]) == pytest.approx(i / FPS, abs=1e-6)
        chunk, pad = item["action"].numpy(), item["action_is_pad"].numpy()
        n = min(CHUNK, len(rows) - i)
        assert chunk.shape == (CHUNK, len(acols)) and list(pad) == [False] * n + [True] * (CHUNK - n)
        assert np.array_equal(chunk[:n], actions[i:i + n].astype(np.float32))  # the next frames' actions
        frame = (255.0 * item[KEY].numpy().transpose(1, 2, 0)).round()
        want = cam.images(run.snapshot(rows[i]))["endoscope"]
        assert frame.shape == (SIZE[1], SIZE[0], 3) and _psnr(frame, want) >= 30.0, i
    cam.close()


def test_fps_picks_the_last_recorded_row_at_or_before_each_frames_time(dataset, tmp_path):
    import pyarrow.parquet as pq

    recs, out = dataset
    run = RecordedRun(recs[1], max_rate_hz=math.inf)
    scols, _ = columns(run.layout, run.rig, run.scene)
    for fps, folder in ((FPS, out), (7, export_lerobot(recs[1:], tmp_path / "ds7", fps=7, image_size=SIZE))):
        table = pq.read_table(folder / "data" / "chunk-000" / "file-000.parquet").to_pydict()
        ep = [k for k, e in enumerate(table["episode_index"]) if e == (1 if folder == out else 0)]
        state = np.array([table["observation.state"][k] for k in ep])
        rows = _rows_by_brute_force(run, fps)
        assert len(ep) == len(rows) == math.floor(run.duration * fps + 1e-6) + 1
        assert np.array_equal(state, run.rows[rows][:, [k for _, k in scols]])
        assert np.allclose([table["timestamp"][k] for k in ep], np.arange(len(ep)) / fps, atol=1e-6)
        assert all(0 <= k / fps - (run.times[r] - run.times[0]) < run.dt + 1e-9 for k, r in enumerate(rows))


def test_a_stereo_camera_gives_left_and_right_videos(tmp_path):
    s0 = Session.from_id("dvrk_peg_transfer")
    scene = s0.scene.model_copy(update={"camera": s0.scene.camera.model_copy(update={"baseline": 0.005})})
    rec = _record(tmp_path / "s.mcap", 200, rate_hz=None, scene=scene)
    out = export_lerobot([rec], tmp_path / "ds", image_size=SIZE)
    ds = _lerobot()("local/vfi_teleop", root=out)
    assert ds.meta.video_keys == ["observation.images.left", "observation.images.right"]
    item = ds[3]
    left, right = (255.0 * item[f"observation.images.{e}"].numpy() for e in ("left", "right"))
    assert _psnr(left, right) < _psnr(left, left)  # two eyes, two views


def test_a_bad_fps_is_one_line_and_writes_nothing(dataset, tmp_path, capsys):
    recs, _ = dataset
    out = tmp_path / "bad"
    assert main(["export", str(recs[1]), "--lerobot", str(out), "--fps", "2000"]) == 2
    err = capsys.readouterr().err
    assert "--fps: a whole number of frames a second, 1 to the recording's 1000 Hz" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    with pytest.raises(SystemExit):  # argparse: usage and the reason, exit 2
        main(["export", str(recs[1]), "--lerobot", str(out), "--fps", "0"])
    assert "must be >= 1, got 0" in capsys.readouterr().err and not out.exists()
