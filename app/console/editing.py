"""Transform gizmos that move a constraint's plane, sphere or cuboid live (operator consoles).

A plane's gizmo sits at its point with its z axis along the normal; a sphere's at its centre
(no rotation); a cuboid's at its centre with the box's orientation. Dragging one sends the new
geometry to the control loop as a command (``commands.constraint_geometry``: checked as a scene
is; a refusal becomes a notification), and the constraint's shapes follow from the next
snapshot. Gizmos are hidden until the panel's "Move shapes" box is ticked; a gizmo not being
dragged follows the snapshot's geometry (an edit through the API or another tab).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from controller.dq import quaternion_from_matrix, rotation_matrix

from ..sim import commands
from ..sim.errors import InputError
from .robot import frame_from_z, set_pose

GIZMO_SCALE = 0.05
HOLD_S = 0.5  # a gizmo dragged less than this ago is not moved to the snapshot's geometry


def gizmo_pose(geometry: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """(position, wxyz) of the gizmo of a constraint with this live geometry; None: no gizmo."""
    if "normal" in geometry:
        return (np.asarray(geometry["point"], float),
                quaternion_from_matrix(frame_from_z(np.asarray(geometry["normal"]))))
    if "wxyz" in geometry:
        return np.asarray(geometry["center"], float), np.asarray(geometry["wxyz"], float)
    if "center" in geometry:
        return np.asarray(geometry["center"], float), np.array([1.0, 0.0, 0.0, 0.0])
    return None


def geometry_of(geometry: dict, position, wxyz) -> dict[str, list[float]]:
    """The live values a gizmo at (position, wxyz) gives a constraint with this geometry."""
    p = [float(x) for x in position]
    if "normal" in geometry:
        return {"point": p, "normal": rotation_matrix(np.asarray(wxyz, float))[:, 2].tolist()}
    if "wxyz" in geometry:
        return {"center": p, "wxyz": [float(x) for x in wxyz]}
    return {"center": p}


class ShapeGizmos:
    """One gizmo per movable constraint of ``loop``'s scene, under ``root``."""

    def __init__(self, scene, loop, snapshot, root: str, on_error: Callable[[str], None]):
        self.loop, self.on_error = loop, on_error
        self.handles: dict[str, Any] = {}
        self._dragged: dict[str, float] = {}
        for c in snapshot.constraints:
            pose = gizmo_pose(c.geometry)
            if pose is None:
                continue
            g = scene.add_transform_controls(f"{root}/{c.id}", scale=GIZMO_SCALE, position=tuple(pose[0]),
                                             wxyz=tuple(pose[1]), depth_test=False, line_width=2.5, visible=False,
                                             disable_rotations="normal" not in c.geometry and "wxyz" not in c.geometry)
            g.on_update(self._callback(c.id, dict(c.geometry)))
            self.handles[c.id] = g

    def _callback(self, cid: str, geometry: dict) -> Callable[[Any], None]:
        def cb(event) -> None:
            self._dragged[cid] = time.monotonic()
            g = event.target
            try:
                self.loop.apply(commands.constraint_geometry(self.loop.scene, cid, geometry_of(geometry, g.position,
                                                                                                g.wxyz)))
            except InputError as exc:
                self.on_error(str(exc))
        return cb

    def show(self, on: bool) -> None:
        for g in self.handles.values():
            g.visible = on

    def sync(self, constraints, now: float) -> None:
        """Move gizmos that nobody drags to the snapshot's geometry."""
        for c in constraints:
            g = self.handles.get(c.id)
            if g is None or now - self._dragged.get(c.id, -1e9) < HOLD_S:
                continue
            p, q = gizmo_pose(c.geometry)
            if np.abs(np.asarray(g.position) - p).max() > 1e-9 or np.abs(np.asarray(g.wxyz) - q).max() > 1e-9:
                set_pose(g, p, q)

    def remove(self) -> None:
        for g in self.handles.values():
            g.remove()
        self.handles.clear()
