"""``vfi-teleop export FILE.mcap... --lerobot DIR [--fps N]``: recordings as a LeRobot dataset (format
v3.0, what lerobot 0.4's ``LeRobotDataset`` reads), one episode per recording.

    DIR/meta/info.json                       fps, features, totals (codebase_version v3.0)
    DIR/meta/stats.json                      min, max, mean, std, count, q01..q99 per feature
    DIR/meta/tasks.parquet                   the task texts
    DIR/meta/episodes/chunk-000/file-000.parquet   per episode: length, tasks, its rows, videos, stats
    DIR/data/chunk-000/file-000.parquet      one row per frame
    DIR/videos/observation.images.<camera>/chunk-000/file-<episode>.mp4   with a scene camera

Each frame (``lerobot_video.frame_rows``: frame k at k / fps s, the last recorded row at or
before it; fps ``--fps``, default 30 with a camera, else the recording's rate) has

    observation.state  (float64) per robot: q (``<robot>.q.<joint>``), the tip position (m,
                       ``<robot>.tip.x``..) and orientation (``<robot>.tip.qw``..), and the jaw
                       (rad, ``<robot>.jaw``) for robots with one (``features.columns``)
    action             (float64) per robot: the desired tool pose of Problem (6), the pose the
                       operator's master or a script commanded (``<robot>.desired.x``..
                       ``.qz``), and the jaw command (``<robot>.jaw_command``) for robots with a jaw
    observation.images.endoscope  (video; ``.left``, ``.right`` for a stereo camera) the row
                       rendered by ``app.render`` (``lerobot_video``)

(lerobot hands the values out as float32 tensors; the files hold the recording's float64)

and ``timestamp`` (s from the episode's start), ``frame_index``, ``episode_index``, ``index``,
``task_index``. The names of every value are in info.json's features; its ``vfi_teleop`` entry
says how the images were made and lists the source files. A file that is not one of our
recordings, or is truncated, or a bad fps stops the export before anything is written; the
dataset is written into DIR.part and renamed to DIR at the end, so DIR is complete or absent.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np

from ..recording.reader import RecordingFile, RecordingFileError
from ..recording.replay import RecordedRun
from ..render.gl import RendererUnavailable
from ..sim.errors import InputError
from .features import columns
from .lerobot_video import QUANTILES, VIDEO_PATH, feature, frame_rows, video_keys, write_videos

CODEBASE_VERSION = "v3.0"
IMAGE_FPS = 30  # frames a second of a dataset with images, unless --fps says


class ExportError(InputError):
    """A recording that cannot be exported, or a folder that cannot be written: one line."""


def _check(path) -> RecordedRun:
    rf = RecordingFile(path)  # RecordingFileError: not MCAP, missing
    if rf.ours is None:
        raise ExportError(f"{path}: not a vfi-teleop recording (no {'vfi_teleop'!r} metadata record): "
                          "--lerobot needs the scene it was recorded on; --csv exports any ROS 2 MCAP")
    if rf.truncated or rf.end is None:
        raise ExportError(f"{path}: the recording is truncated or was not closed "
                          f"({rf.truncated or 'no end record'}); --lerobot exports complete recordings only")
    run = RecordedRun(path, max_rate_hz=math.inf)
    if not len(run.steps):
        raise ExportError(f"{path}: holds no recorded period")
    return run


def _columns(run: RecordedRun) -> tuple[list[tuple[str, int]], list[tuple[str, int]]]:
    """(name, row index) of the state and the action (``features.columns``)."""
    return columns(run.layout, run.rig, run.scene)


def _fps(run: RecordedRun) -> int:
    rate = run.file.ours.get("rate_hz", "null")
    fps = 1.0 / run.dt if rate in ("null", "None", "") else float(rate)
    if abs(fps - round(fps)) > 1e-6 or round(fps) < 1:
        raise ExportError(f"{run.file.path}: recorded at {fps:g} Hz; a LeRobot dataset needs a whole number of "
                          "frames a second")
    return int(round(fps))


def _frame_rate(run: RecordedRun, fps: int | None, images: bool) -> int:
    """The dataset's fps: ``fps``, else IMAGE_FPS with images, else the recording's rate."""
    rate = _fps(run)
    if fps is None:
        return min(IMAGE_FPS, rate) if images else rate
    if not isinstance(fps, int) or isinstance(fps, bool) or not 1 <= fps <= rate:
        raise ExportError(f"--fps: a whole number of frames a second, 1 to the recording's {rate} Hz "
                          f"({run.file.path}), got {fps!r}")
    return fps


def _task(run: RecordedRun, task: str | None) -> str:
    if task:
        return task
    meta = run.file.ours
    what = meta.get("experiment") or meta.get("sweep_task")
    return f"{what} on scene {run.scene.id}" if what else f"teleoperation in scene {run.scene.id} ({run.scene.title})"


def _stats(x: np.ndarray) -> dict:
    x = np.asarray(x, float).reshape(len(x), -1)
    out = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0), "count": np.array([len(x)])}
    for q in QUANTILES:
        out[f"q{int(round(100 * q)):02d}"] = np.quantile(x, q, axis=0)
    return out


def _merge(parts: list[dict]) -> dict:
    """Stats of the whole dataset from the episodes' (exact for min, max, mean, std, count;
    the quantiles weighted by the episodes' lengths, as lerobot's aggregate does)."""
    n = np.array([p["count"][0] for p in parts], float)
    w = n / n.sum()
    mean = sum(wi * p["mean"] for wi, p in zip(w, parts))
    var = sum(wi * (p["std"] ** 2 + (p["mean"] - mean) ** 2) for wi, p in zip(w, parts))
    out = {"min": np.min([p["min"] for p in parts], 0), "max": np.max([p["max"] for p in parts], 0),
           "mean": mean, "std": np.sqrt(var), "count": np.array([int(n.sum())])}
    for k in parts[0]:
        if k.startswith("q"):
            out[k] = sum(wi * p[k] for wi, p in zip(w, parts))
    return out


def export_lerobot(paths: list, out, task: str | None = None, fps: int | None = None, image_size=None) -> Path:
    """Write the dataset of recordings ``paths`` into folder ``out`` (which must not exist, or
    be empty); returns it. ``fps``: frames a second (module docstring); ``image_size`` (w, h):
    the videos' (default the scene camera's resolution). ExportError / RecordingFileError before
    anything is written (a renderer that cannot start: before any video)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ExportError(f"--lerobot {out}: exists and is not an empty folder; give a new folder")
    if not paths:
        raise ExportError("--lerobot: give at least one recording")
    runs = [_check(p) for p in paths]
    state_cols, action_cols = _columns(runs[0])
    rate = _fps(runs[0])
    for p, r in zip(paths[1:], runs[1:]):
        if _columns(r) != (state_cols, action_cols) or _fps(r) != rate or r.scene.camera != runs[0].scene.camera:
            raise ExportError(f"{p}: its robots, joints, camera or rate differ from {paths[0]}'s; one dataset holds "
                              "recordings of one scene's robots at one rate")
    cam, keys = None, []
    if runs[0].scene.camera is not None:
        try:
            cam, keys = video_keys(runs[0].rig, None, image_size)
        except ValueError as exc:
            raise ExportError(str(exc)) from None
    fps = _frame_rate(runs[0], fps, cam is not None)
    tasks: list[str] = []
    episodes, frames, ep_stats = [], [], []
    index = 0
    si = np.array([k for _, k in state_cols])
    ai = np.array([k for _, k in action_cols])
    for e, run in enumerate(runs):
        text = _task(run, task)
        if text not in tasks:
            tasks.append(text)
        picked = frame_rows(run.times, fps)
        rows = run.rows[picked]
        n = len(rows)
        st, ac = rows[:, si], rows[:, ai]
        if not (np.all(np.isfinite(st)) and np.all(np.isfinite(ac))):
            raise ExportError(f"{paths[e]}: a recorded state or action value is missing (NaN)")
        ts = (np.arange(n) / fps).astype(np.float32)
        cols = {"observation.state": st, "action": ac, "timestamp": ts, "frame_index": np.arange(n),
                "episode_index": np.full(n, e), "index": np.arange(index, index + n),
                "task_index": np.full(n, tasks.index(text))}
        frames.append(cols)
        ep_stats.append({k: _stats(v) for k, v in cols.items()})
        episodes.append({"episode_index": e, "tasks": [text], "length": n, "data/chunk_index": 0,
                         "data/file_index": 0, "dataset_from_index": index, "dataset_to_index": index + n,
                         "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        for k in keys:  # one video file per episode: the episode starts at its time 0
            episodes[-1].update({f"videos/{k}/chunk_index": 0, f"videos/{k}/file_index": e,
                                 f"videos/{k}/from_timestamp": 0.0, f"videos/{k}/to_timestamp": n / fps})
        index += n
    features = {
        "observation.state": {"dtype": "float64", "shape": [len(state_cols)], "names": [n for n, _ in state_cols]},
        "action": {"dtype": "float64", "shape": [len(action_cols)], "names": [n for n, _ in action_cols]},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
        **{k: feature(cam, fps) for k in keys},
    }
    part = out.with_name(out.name + ".part")
    shutil.rmtree(part, ignore_errors=True)
    try:
        (part / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
        (part / "data" / "chunk-000").mkdir(parents=True)
        for e, run in enumerate(runs):
            if keys:
                ep_stats[e].update(write_videos(run, frame_rows(run.times, fps), fps, cam, keys, part, e))
        vec = {"observation.state": len(state_cols), "action": len(action_cols)}
        arrays = {}
        for k in (k for k in features if k not in keys):
            v = np.concatenate([f[k] for f in frames])
            if k in vec:
                arrays[k] = pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1), pa.float64()), vec[k])
            else:
                arrays[k] = pa.array(v, pa.float32() if k == "timestamp" else pa.int64())
        pq.write_table(pa.table(arrays), part / "data" / "chunk-000" / "file-000.parquet")
        ep = {k: [e[k] for e in episodes] for k in episodes[0]}
        for feat in features:
            for stat in ep_stats[0][feat]:
                ep[f"stats/{feat}/{stat}"] = [s[feat][stat].tolist() for s in ep_stats]
        pq.write_table(pa.table(ep), part / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
        pq.write_table(pa.table({"task_index": list(range(len(tasks))),
                                 "__index_level_0__": tasks}).replace_schema_metadata(
            {"pandas": json.dumps({"index_columns": ["__index_level_0__"], "column_indexes": [], "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
                 "metadata": None},
                {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object",
                 "metadata": None}], "pandas_version": "2.0.0"})}), part / "meta" / "tasks.parquet")
        stats = {feat: {k: v.tolist() for k, v in _merge([s[feat] for s in ep_stats]).items()} for feat in features}
        (part / "meta" / "stats.json").write_text(json.dumps(stats, indent=1))
        info = {
            "codebase_version": CODEBASE_VERSION, "robot_type": runs[0].scene.id,
            "total_episodes": len(runs), "total_frames": index, "total_tasks": len(tasks),
            "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200, "fps": fps,
            "splits": {"train": f"0:{len(runs)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": VIDEO_PATH if keys else None, "features": features,
            "vfi_teleop": {"images": _images_note(cam, keys),
                           "units": "SI (m, rad); quaternions w, x, y, z",
                           "sources": [str(p) for p in paths], "scene": runs[0].scene.id},
        }
        (part / "meta" / "info.json").write_text(json.dumps(info, indent=4))
        if out.exists():
            out.rmdir()
        part.replace(out)
    except OSError as exc:
        shutil.rmtree(part, ignore_errors=True)
        raise ExportError(f"--lerobot {out}: cannot write the dataset ({exc.strerror or exc})") from None
    except RendererUnavailable as exc:
        shutil.rmtree(part, ignore_errors=True)
        raise ExportError(f"--lerobot {out}: the endoscope videos: {exc}") from None
    except BaseException:
        shutil.rmtree(part, ignore_errors=True)
        raise
    return out


def _images_note(cam, keys) -> str:
    if not keys:
        return "none: the scene declares no [camera], so the dataset is state only"
    return (f"{', '.join(keys)}: rendered from the recorded rows by app.render (moderngl on EGL) at "
            f"{cam.width} x {cam.height} from the frames' rows, not read from the recording; H.264, yuv420p")


__all__ = ["ExportError", "RecordingFileError", "export_lerobot"]
