"""How fast the renderer draws a scene: images a second at the scene camera's resolution.

    rate = images_per_second("dvrk_peg_transfer")    # {"images_per_s": ..., "draw_ms": {...}, ...}

A scene without a ``[camera]`` (panda_laparoscopy) is seen by ``bench_camera``: 640 x 480, from the
front and above its first tool's tip. The state is the scene's start, drawn again and again (each
image still poses every link and reads the pixels back). Each image is timed on its own: the rate
is 1 / the median time, beside the median and 99th percentile of the drawing and of its JPEG
encoding (``process.encode_jpeg``), in ms.
"""

from __future__ import annotations

import time

import numpy as np

from ..sim.camera import CameraSpec
from ..sim.session import Session
from .process import encode_jpeg
from .renderer import Renderer


def bench_camera(snap) -> CameraSpec:
    """A 640 x 480 camera 45 cm in front of and 35 cm above the first tool's tip, looking 15 cm above it."""
    tip = np.asarray(snap.robots[0].tip.position, float)
    return CameraSpec(position=(tip + [0.0, -0.45, 0.35]).tolist(), look_at=(tip + [0.0, 0.0, 0.15]).tolist(),
                      fov=1.0, resolution=[640, 480])


def images_per_second(scene_id: str, images: int = 60, overlay: bool = False) -> dict:
    """Images a second (1 / the median, after 3 unmeasured ones), draw and JPEG ms (median, p99), the
    triangles drawn and the resolution."""
    s = Session.from_id(scene_id)
    snap = s.snapshot()
    r = Renderer(s.rig, camera=None if s.scene.camera is not None else bench_camera(snap), overlay=overlay)
    try:
        for _ in range(3):
            r.render(snap)
        draw, jpeg = [], []
        for _ in range(images):
            t0 = time.perf_counter()
            eyes = r.render(snap)
            t1 = time.perf_counter()
            for e in eyes:
                encode_jpeg(e)
            draw.append(t1 - t0)
            jpeg.append(time.perf_counter() - t1)
        return {"scene": scene_id, "images_per_s": len(r.infos) / float(np.median(draw)), "draw_ms": _ms(draw),
                "jpeg_ms": _ms(jpeg), "triangles": r.triangles, "resolution": list(r.spec.resolution),
                "eyes": len(r.infos), "overlay": overlay}
    finally:
        r.close()


def _ms(seconds: list[float]) -> dict:
    return {"median": 1e3 * float(np.median(seconds)), "p99": 1e3 * float(np.percentile(seconds, 99))}
