"""What a ROS subscriber of the bridge's images must have received (the ROS 1 and ROS 2 tests')."""

from __future__ import annotations

import base64
import io
import math

import httpx
import numpy as np
import pytest
from PIL import Image

from app.bridge.images import FORMAT
from app.render.intrinsics import camera_info
from app.sim.scene import load_scene


def check_received(out: dict, base: str, scene_id: str = "dvrk_peg_transfer") -> None:
    """JPEGs at the camera's resolution showing what the API's camera.jpg shows (the session stands
    still), a CameraInfo whose K is the camera's, frame ids and format as the bridge names them,
    stamps on the wall clock."""
    cam = load_scene(scene_id).camera
    got = np.asarray(Image.open(io.BytesIO(base64.b64decode(out["jpeg"]))).convert("RGB"), float)
    w, h = cam.resolution
    assert got.shape == (h, w, 3)
    api = httpx.get(f"{base}/api/sessions/default/camera.jpg", timeout=120)
    assert api.status_code == 200, api.text
    want = np.asarray(Image.open(io.BytesIO(api.content)).convert("RGB"), float)
    psnr = 10 * math.log10(255.0 ** 2 / max(np.mean((got - want) ** 2), 1e-12))
    assert psnr >= 30.0, psnr
    assert out["format"] == FORMAT and out["frame"] == "endoscope_left"
    info, expect = out["info"], camera_info(cam.fov, cam.resolution)
    assert (info["width"], info["height"]) == (w, h)
    assert info["K"] == pytest.approx(list(expect.K), abs=1e-9)
    f = 0.5 * h / math.tan(0.5 * cam.fov)  # the pinhole of a vertical fov, independently
    assert info["K"] == pytest.approx([f, 0, (w - 1) / 2, 0, f, (h - 1) / 2, 0, 0, 1], abs=1e-9)
    assert info["P"] == pytest.approx(list(expect.P), abs=1e-9) and info["D"] == [0.0] * 5
    assert info["distortion_model"] == "plumb_bob" and info["frame"] == "endoscope_left"
    assert all(abs(out["now"] - s) < 120.0 for s in out["stamps"])  # the transport's (wall) clock
    assert out["stamps"] == sorted(out["stamps"]) and len(set(out["stamps"])) == len(out["stamps"])
