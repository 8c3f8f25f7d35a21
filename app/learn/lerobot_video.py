"""The endoscope videos of a LeRobot dataset, and which recorded rows become its frames.

``frame_rows(times, fps)``: frame k of an episode is at ``timestamp = k / fps`` s from the
recording's first row and holds the last recorded row at or before that time (within one
recorded period of it); ``--fps`` resamples the 1 kHz periods so.

``write_videos`` renders each frame's row (``RecordedRun.snapshot``, ``images.Endoscope`` at the
scene camera's resolution unless told) and encodes one MP4 per camera and episode, as lerobot
0.4's v3 layout names them (``videos/observation.images.<camera>/chunk-000/file-<episode>.mp4``),
in a format its decoder (torchcodec) reads: H.264 (libx264), yuv420p, a key frame every
``GOP`` frames (lerobot's own default ``g``, for fast random access), ``CRF`` quality. The
images are rendered from the rows even when the recording holds its own (JPEG, at its own
stamps): the dataset's frames are then the renderer's, deterministic, at the frames' rows.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .images import Endoscope

CODEC, PIX_FMT, GOP, CRF = "h264", "yuv420p", 2, 20
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # the stats' quantiles (q01 .. q99), of every feature
STATS_FRAMES, STATS_WIDTH = 100, 160  # image stats from at most this many frames, this many pixels wide


def frame_rows(times: np.ndarray, fps: int) -> np.ndarray:
    """The row of each frame (module docstring): ``times`` (s) the recorded rows'."""
    t = np.asarray(times, float) - float(times[0])
    n = int(math.floor(t[-1] * fps + 1e-6)) + 1
    return np.searchsorted(t, np.arange(n) / fps + 1e-9, side="right") - 1


def video_keys(rig, camera=None, image_size=None) -> tuple[Endoscope, list[str]]:
    """The episode's camera (at the scene camera's own resolution by default) and its features' keys."""
    spec = camera if camera is not None else rig.scene.camera
    size = image_size if image_size is not None or spec is None else spec.resolution
    cam = Endoscope(rig, camera, size, "--lerobot")
    if cam.width % 2 or cam.height % 2:
        raise ValueError(f"--lerobot: the camera's resolution {cam.width} x {cam.height} must be even for "
                         f"{PIX_FMT} video; give the scene's [camera] an even resolution")
    return cam, [f"observation.images.{n}" for n in cam.names]


def feature(cam: Endoscope, fps: int) -> dict:
    """info.json's feature of one camera's video (lerobot's ``get_video_info`` fields)."""
    return {"dtype": "video", "shape": [cam.height, cam.width, 3], "names": ["height", "width", "channels"],
            "info": {"video.height": cam.height, "video.width": cam.width, "video.codec": CODEC,
                     "video.pix_fmt": PIX_FMT, "video.is_depth_map": False, "video.fps": fps,
                     "video.channels": 3, "has_audio": False}}


def write_videos(run, rows: np.ndarray, fps: int, cam: Endoscope, keys: list[str], root: Path,
                 episode: int) -> dict:
    """Render rows ``rows`` of ``run`` and encode them (module docstring); {key: image stats}."""
    import av

    every = max(1, math.ceil(len(rows) / STATS_FRAMES))
    stride = max(1, cam.width // STATS_WIDTH)
    samples = {k: [] for k in keys}
    outs, streams = [], []
    try:
        for k in keys:
            path = root / VIDEO_PATH.format(video_key=k, chunk_index=0, file_index=episode)
            path.parent.mkdir(parents=True, exist_ok=True)
            out = av.open(str(path), "w")
            outs.append(out)
            st = out.add_stream("libx264", rate=fps, options={"g": str(GOP), "crf": str(CRF)})
            st.width, st.height, st.pix_fmt = cam.width, cam.height, PIX_FMT
            streams.append(st)
        for n, i in enumerate(rows):
            for k, out, st, img in zip(keys, outs, streams, cam.images(run.snapshot(int(i))).values()):
                out.mux(st.encode(av.VideoFrame.from_ndarray(img, format="rgb24")))
                if n % every == 0:
                    samples[k].append(img[::stride, ::stride])
        for out, st in zip(outs, streams):
            out.mux(st.encode())
    finally:
        for out in outs:
            out.close()
    return {k: image_stats(np.stack(v)) for k, v in samples.items()}


def image_stats(frames: np.ndarray) -> dict:
    """Per channel (shape (3, 1, 1), values in [0, 1] as lerobot's stats of images): min, max, mean,
    std, count (the frames) and the quantiles."""
    x = frames.reshape(-1, 3).astype(float) / 255.0

    def per_channel(v):
        return np.asarray(v, float).reshape(3, 1, 1)

    out = {"min": per_channel(x.min(0)), "max": per_channel(x.max(0)), "mean": per_channel(x.mean(0)),
           "std": per_channel(x.std(0)), "count": np.array([len(frames)])}
    for q in QUANTILES:
        out[f"q{int(round(100 * q)):02d}"] = per_channel(np.quantile(x, q, axis=0))
    return out
