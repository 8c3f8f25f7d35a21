"""The master handles of a console: gizmos in each master's registration frame, force arrows.

Each master has a frame node ``<root>/registration/<name>`` posed at its registration: rotated by
r_reg (master coordinates -> world: the world's, or the camera's for ``registration =
"camera"``) and placed so that the handle appears where its master position is in the world
at the start. Under it are the handle ``.../masters/<name>`` (a transform gizmo in an operator
view, a frame in a watch view: its pose is the master pose, in master coordinates), the master's name, and the
force Gamma of eq. (7) as an arrow (``ARROW_M_PER_N``) with a label in N, both in master
coordinates. So dragging the handle along its own x moves the tool along the registration
frame's x: on the screen in the endoscope view, what you drag is where the tool goes. When the
registration changes (another frame, a camera that moved) the node turns about the handle,
which stays where it is.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from controller.dq import rotate

from ..sim.snapshot import MasterState, Snapshot
from .robot import set_pose

ARROW_M_PER_N = 0.01  # force arrow length: 1 cm per newton
ARROW_MIN_N = 0.01  # smaller forces hide the arrow
GIZMO_SCALE = 0.04
FORCE_COLOR = (230, 90, 20)


class MasterHandles:
    """The handles of ``snap``'s masters under ``root``; ``on_drag(name, event)`` for a gizmo's updates."""

    def __init__(self, scene, snap: Snapshot, root: str, read_only: bool, on_drag: Callable[[str, Any], None]):
        self.frames: dict[str, Any] = {}
        self.gizmos: dict[str, Any] = {}
        self.arrows: dict[str, Any] = {}
        self.force_labels: dict[str, Any] = {}
        self._arrow_sent: dict[str, tuple] = {}
        self._registration: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # name -> (node position, r_reg)
        for m in snap.masters:
            name, base = m.name, f"{root}/registration/{m.name}"
            p, r_reg = np.asarray(m.position), np.asarray(m.registration_wxyz)
            t_node = p - rotate(r_reg, p)
            self._registration[name] = (t_node, r_reg)
            self.frames[name] = scene.add_frame(base, show_axes=False, position=t_node, wxyz=r_reg)
            if read_only:
                g = scene.add_frame(f"{base}/masters/{name}", axes_length=0.02, axes_radius=0.001,
                                    position=m.position, wxyz=m.wxyz)
            else:
                g = scene.add_transform_controls(f"{base}/masters/{name}", scale=GIZMO_SCALE, position=m.position,
                                                 wxyz=m.wxyz, depth_test=False, line_width=3.0)
                g.on_update(lambda event, _name=name: on_drag(_name, event))
            scene.add_label(f"{base}/masters/{name}/name", f"master {name}", position=(0.0, 0.0, -0.012),
                            font_screen_scale=0.8, anchor="top-center")
            self.gizmos[name] = g
            self.arrows[name] = scene.add_arrows(f"{base}/force/{name}", np.zeros((1, 2, 3), np.float32), FORCE_COLOR,
                                                 shaft_radius=0.0012, head_radius=0.003, head_length=0.006,
                                                 visible=False)
            self.force_labels[name] = scene.add_label(f"{base}/force/{name}_label", "0.00 N", position=m.position,
                                                      font_screen_scale=0.9, anchor="bottom-left", visible=False)

    def remove(self) -> None:
        for g in self.gizmos.values():
            g.remove()

    def draw(self, m: MasterState, dragging: bool) -> None:
        """The handle at the master's pose (unless the operator is dragging it), its registration
        frame, and its force arrow."""
        self._follow_registration(m)
        g = self.gizmos[m.name]
        p = np.asarray(m.position)
        if not dragging and (np.abs(np.asarray(g.position) - p).max() > 1e-6
                             or np.abs(np.asarray(g.wxyz) - np.asarray(m.wxyz)).max() > 1e-6):
            set_pose(g, p, m.wxyz)  # moved by the API, a device, a reset or another view
        key = (m.position, m.force)
        if key == self._arrow_sent.get(m.name):
            return
        self._arrow_sent[m.name] = key
        arrow, label = self.arrows[m.name], self.force_labels[m.name]
        show = m.force_n >= ARROW_MIN_N
        if show:
            end = p + ARROW_M_PER_N * np.asarray(m.force)
            arrow.points = np.array([[p, end]], np.float32)
            set_pose(label, end)
            text = f"{m.force_n:.2f} N"
            if label.text != text:
                label.text = text
        if arrow.visible != show:
            arrow.visible = show
            label.visible = show

    def _follow_registration(self, m: MasterState) -> None:
        """Turn the frame node to a new r_reg about the handle, which keeps its world position."""
        t_node, r_old = self._registration[m.name]
        r_new = np.asarray(m.registration_wxyz)
        if np.abs(r_new - r_old).max() <= 1e-9:
            return
        p = np.asarray(m.position)
        t_new = t_node + rotate(r_old, p) - rotate(r_new, p)
        self._registration[m.name] = (t_new, r_new)
        set_pose(self.frames[m.name], t_new, r_new)

    def world_position(self, name: str, p) -> np.ndarray:
        """Where a master position (master coordinates) is drawn in the world."""
        t_node, r_reg = self._registration[name]
        return t_node + rotate(r_reg, np.asarray(p, float))
