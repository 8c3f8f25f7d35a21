"""The scene's endoscope camera in the console: its frustum, and the endoscope view.

In the normal view the camera is drawn as a frustum at its pose (``add_camera_frustum``: the
OpenCV convention of the scene's camera, +z the view direction, +y down in the image). The
endoscope view puts each browser's camera at the endoscope's pose with its vertical field of
view (viser's per-client camera: position, look-at point along +z, up along -y), hides the
frustum, and follows the endoscope when it moves (a camera carried by a robot); turning it off
gives each browser back the view it had. Browsers that connect while it is on get it too.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controller.dq import rotation_matrix

from ..sim.snapshot import CameraState

FRUSTUM_COLOR = (40, 110, 200)
FRUSTUM_SCALE = 0.03  # m: the drawn frustum's depth
LOOK_DISTANCE = 0.1  # m: the look-at point along the view direction (the orbit centre)
NEAR = 0.002  # m


class Endoscope:
    """The camera ``cam`` of one attached loop, drawn under ``root`` in ``server``'s scene."""

    def __init__(self, server, cam: CameraState, root: str):
        self.server, self.on = server, False
        self.frustum = server.scene.add_camera_frustum(f"{root}/endoscope", fov=cam.fov, aspect=cam.aspect,
                                                       scale=FRUSTUM_SCALE, color=FRUSTUM_COLOR, thickness=2.0,
                                                       thickness_units="screen", position=cam.position,
                                                       wxyz=cam.wxyz)
        self.camera = cam
        self._saved: dict[int, tuple] = {}  # client id -> its camera before the endoscope view

    def set_view(self, on: bool) -> None:
        """Every browser's camera to the endoscope (on) or back to its own view (off)."""
        self.on = on
        self.frustum.visible = not on
        for client in list(self.server.get_clients().values()):
            self.apply(client) if on else self._restore(client)

    def update(self, cam: CameraState) -> None:
        """A new pose of the camera (it rides a robot): the frustum and, in the view, every browser."""
        if cam == self.camera:
            return
        self.camera = cam
        self.frustum.position, self.frustum.wxyz = cam.position, cam.wxyz
        if self.on:
            for client in list(self.server.get_clients().values()):
                self.apply(client)

    def apply(self, client: Any) -> None:
        """Put one browser's camera at the endoscope (keeping its own view to come back to)."""
        cam = client.camera
        try:
            if client.client_id not in self._saved:
                self._saved[client.client_id] = (cam.position.copy(), cam.look_at.copy(), cam.up_direction.copy(),
                                                 cam.fov, cam.near)
            R = rotation_matrix(np.asarray(self.camera.wxyz))
            p = np.asarray(self.camera.position)
            with client.atomic():
                cam.position = p
                cam.look_at = p + LOOK_DISTANCE * R[:, 2]
                cam.up_direction = -R[:, 1]
                cam.fov = self.camera.fov
                cam.near = NEAR
        except AssertionError:  # the browser has not told its camera yet: it gets the view on connect
            pass

    def _restore(self, client: Any) -> None:
        saved = self._saved.pop(client.client_id, None)
        if saved is None:
            return
        cam = client.camera
        with client.atomic():
            cam.position, cam.look_at, cam.up_direction, cam.fov, cam.near = saved

    def remove(self) -> None:
        if self.on:
            self.set_view(False)
        self.frustum.remove()
