"""The render benchmark: images a second, and a served session recorded with its images.

Two measures. The renderer alone (``app.render.bench.images_per_second``): 640 x 480 images of
``dvrk_peg_transfer`` (its camera) and ``panda_laparoscopy`` (a bench camera), each image timed.
Then a served session as ``serve`` runs it (the control loop in its process), driven by an
operator's master poses at 20 Hz (``bench_record``), recorded for ``seconds`` s with every period
and its render process's images (30 Hz): the control loop's periods on time meanwhile, the file's
bytes a minute, the images written and lost, the render process's time per image (draw and
JPEG, from its ``Image.seconds``), and ``replay --check`` on the file (bit for bit, and every
image within its PSNR).
"""

from __future__ import annotations

import time

import numpy as np

from ..recording.check import check_recording
from ..recording.reader import RecordingFile
from ..sim.scene import DEFAULT_SCENE
from .bench_record import _window, driven_session


def bench_render(scene: str = DEFAULT_SCENE, seconds: float = 60.0, check: bool = True) -> dict:
    """A served session of ``scene`` recorded with its images for ``seconds`` s (module docstring)."""
    with driven_session(scene) as (reg, live):
        info = reg.recordings.start(live, images=True)
        proc = reg.recordings.renders.process(live)
        costs: list[float] = []
        proc.subscribe(lambda im: costs.append(im.seconds) if im.jpegs else None)
        time.sleep(1.0)
        window = _window(live.loop, seconds)
        done = reg.recordings.stop(live.id, info["id"])
        path = reg.recordings.root / live.id / f"{info['id']}.mcap"
        end = RecordingFile(path).end or {}
        result = check_recording(path) if check else None
        minutes = done["duration"] / 60.0
        return {"scene": scene, "seconds": seconds, "recording": window, "size_bytes": done["size"],
                "mb_per_minute": done["size"] / 1e6 / minutes if minutes else None,
                "duration": done["duration"], "images": int(end.get("images", 0)),
                "images_lost": int(end.get("images_lost", 0)), "rows_lost": done["rows_lost"],
                "image_ms": {"median": 1e3 * float(np.median(costs)), "p99": 1e3 * float(np.percentile(costs, 99))}
                if costs else None, "images_unavailable": done["images_unavailable"],
                "check": None if result is None else result.text(path.name),
                "ok": None if result is None else result.ok}
