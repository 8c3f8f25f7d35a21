"""The endoscope's intrinsics as ``sensor_msgs/CameraInfo`` gives them, and the matching GL projection.

OpenCV's pinhole model (camera frame: +x the image's right, +y its down, +z the view direction;
pixel (u, v) with (0, 0) the centre of the top-left pixel):

    u = fx x / z + cx,   v = fy y / z + cy,   fy = (h / 2) / tan(fov / 2),   fx = fy (square pixels),
    cx = (w - 1) / 2,    cy = (h - 1) / 2

with ``fov`` the scene camera's vertical field of view and (w, h) its resolution. No distortion
(``D`` = 0, plumb_bob), ``R`` = identity. A stereo pair (the scene camera's ``baseline`` b) is two
such cameras, the right one b along the left one's +x: its ``P`` has ``P[0, 3] = -fx b``, so a point
at depth z shows a disparity u_left - u_right = fx b / z.

``projection(info, near, far)`` is the 4 x 4 matrix that takes a point of the camera frame to GL's
clip space such that GL's pixel (i, j) is the pixel (u, v) = (i, j): GL counts rows from the bottom
of its framebuffer, so the image is drawn upside down in it and ``glReadPixels``, which reads the
bottom row first, gives the image top row first, as OpenCV stores it (no flip).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraInfo:
    """One eye's ``sensor_msgs/CameraInfo``: width, height (pixels), K, D, R, P (row major)."""

    width: int
    height: int
    K: tuple[float, ...]  # 3 x 3
    D: tuple[float, ...]  # plumb_bob k1, k2, t1, t2, k3
    R: tuple[float, ...]  # 3 x 3
    P: tuple[float, ...]  # 3 x 4
    distortion_model: str = "plumb_bob"

    @property
    def k(self) -> np.ndarray:
        return np.array(self.K).reshape(3, 3)

    def pixel(self, point_in_camera) -> tuple[float, float]:
        """(u, v) of a point given in this eye's camera frame (m), by K."""
        p = self.k @ np.asarray(point_in_camera, float)
        return float(p[0] / p[2]), float(p[1] / p[2])

    def to_json(self) -> dict:
        return {"width": self.width, "height": self.height, "distortion_model": self.distortion_model,
                "K": list(self.K), "D": list(self.D), "R": list(self.R), "P": list(self.P)}


def camera_info(fov: float, resolution, baseline: float = 0.0) -> CameraInfo:
    """The CameraInfo of an eye with vertical field of view ``fov`` (rad) at ``resolution`` (w, h);
    ``baseline`` (m): this is the right eye of a pair that far apart (0: the left, or a mono camera)."""
    w, h = (int(n) for n in resolution)
    f = 0.5 * h / math.tan(0.5 * fov)
    cx, cy = 0.5 * (w - 1), 0.5 * (h - 1)
    return CameraInfo(w, h, (f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0), (0.0,) * 5,
                      (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
                      (f, 0.0, cx, -f * float(baseline) if baseline else 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0))


def projection(info: CameraInfo, near: float, far: float) -> np.ndarray:
    """Camera frame (OpenCV) -> GL clip space, for the pixels of ``info`` (module docstring).

    GL's pixel (i, j) has its centre at x_ndc = (2 i + 1) / w - 1, y_ndc = (2 j + 1) / h - 1; with
    (i, j) = (u, v) this solves to the rows below (clip w = z, the depth in front of the camera)."""
    w, h = info.width, info.height
    fx, cx, fy, cy = info.K[0], info.K[2], info.K[4], info.K[5]
    return np.array([
        [2.0 * fx / w, 0.0, (2.0 * cx + 1.0 - w) / w, 0.0],
        [0.0, 2.0 * fy / h, (2.0 * cy + 1.0 - h) / h, 0.0],
        [0.0, 0.0, (far + near) / (far - near), -2.0 * far * near / (far - near)],
        [0.0, 0.0, 1.0, 0.0],
    ])
