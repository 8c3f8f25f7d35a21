"""World geometry and constraint shapes of a scene, drawn once and recoloured by state.

Static geometry (board, pegs, bodies, entry points, boxes) is sent once. Each constraint is
drawn from its shapes (``app.sim.shapes``, declared by its kind), one drawing per shape type.
Per frame only what changed is sent: the pose of a tool's safety volume when its robot moved,
a colour when a constraint changed state, the normal arrow of a plane under its tool, and a
constraint's shapes again when its live geometry (the snapshot's) changed.

States, from the snapshot's constraint state (distance d, safe distance d_safe):
margin = d - d_safe in a restricted zone (eq. 4), d_safe - d in a safe zone (eq. 5);
disabled -> grey, margin < 0 (violated) -> red, margin < max(d_safe, ACTIVE_BAND)
(d within about twice the safe distance) -> amber, else neutral.
"""

from __future__ import annotations

import numpy as np
import trimesh
import viser

from controller.dq import quaternion_from_matrix, rotation_matrix

from ..sim.kinds import KIND_OF
from ..sim.shapes import BoxEdges, PlaneQuad, Sphere, TipBall, ToolCapsule
from ..sim.snapshot import ConstraintState
from .robot import frame_from_z, set_pose

ACTIVE_BAND = 0.005  # m: a constraint closer than this to its limit is "active" even if d_safe is tiny
COLORS = {
    "disabled": (150, 150, 150),
    "inactive": (90, 170, 230),
    "active": (255, 176, 0),
    "violated": (230, 40, 40),
}
BOARD_COLOR = (222, 226, 214)
PEG_COLOR = (90, 90, 100)
ENTRY_COLOR = (40, 40, 40)
BOX_COLOR = (120, 120, 120)


def constraint_margin(c: ConstraintState, zone: str) -> float | None:
    """Signed distance to the limit (m; < 0 violated) of one constraint state."""
    if c.distance is None:
        return None
    if KIND_OF[c.kind].JOINT_SPACE:  # a joint margin
        return float(c.distance)
    return (c.safe_distance - c.distance) if zone == "safe" else (c.distance - c.safe_distance)


def constraint_state(c: ConstraintState, zone: str) -> str:
    if not c.enabled:
        return "disabled"
    if c.violation > 1e-6:
        return "violated"
    m = constraint_margin(c, zone)
    if m is None:
        return "inactive"
    if m < 0.0:
        return "violated"
    if m < max(c.safe_distance, ACTIVE_BAND):
        return "active"
    return "inactive"


def _mesh(scene, name, m: trimesh.Trimesh, color, opacity=None, **kw):
    return scene.add_mesh_simple(name, np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32),
                                 color=color, opacity=opacity, **kw)


def box_edges(center, half, R) -> np.ndarray:
    """The 12 edges (12, 2, 3) of a cuboid."""
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    corners = (s * np.asarray(half)) @ np.asarray(R).T + np.asarray(center)
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(s[i] != s[j]) == 1]
    return np.array([[corners[i], corners[j]] for i, j in edges])


class WorldVisual:
    """Board, pegs, boxes, entry points and bodies of ``scene.world`` (static)."""

    def __init__(self, scene: viser.SceneApi, sc, root: str = "/world"):
        w = sc.world
        if w.board is not None:
            b = w.board
            _mesh(scene, f"{root}/board", trimesh.creation.box(extents=b.size), BOARD_COLOR, position=tuple(b.center))
            pegs = [trimesh.creation.cylinder(radius=0.5 * b.peg_diameter, height=b.peg_height,
                                              transform=trimesh.transformations.translation_matrix(
                                                  [b.center[0] + x, b.center[1] + y, b.top + 0.5 * b.peg_height]))
                    for x, y in b.pegs]
            if pegs:
                _mesh(scene, f"{root}/pegs", trimesh.util.concatenate(pegs), PEG_COLOR)
        for name, body in w.bodies.items():
            scene.add_icosphere(f"{root}/bodies/{name}", radius=1.0, color=tuple(body.color), subdivisions=4,
                                scale=tuple(body.semi_axes), position=tuple(body.center), opacity=0.3)
        for name, p in w.entry_points.items():
            scene.add_icosphere(f"{root}/entry/{name}", radius=0.0015, color=ENTRY_COLOR, position=tuple(p))
        for name, box in w.boxes.items():
            scene.add_line_segments(f"{root}/boxes/{name}", box_edges(box.center, box.half_extents,
                                                                      rotation_matrix(np.asarray(box.wxyz))),
                                    BOX_COLOR, thickness=0.0006)


class ConstraintVisuals:
    """The shapes of every constraint, coloured by state; see the module docstring."""

    def __init__(self, scene: viser.SceneApi, rig, root: str = "/constraints"):
        self.scene, self.rig, self.root = scene, rig, root
        self.zone: dict[str, str] = {}
        self.state: dict[str, str] = {}
        self.tinted: dict[str, list] = {}  # id -> handles whose colour shows the state
        self.movers: dict[str, list[tuple]] = {}  # id -> (shape, handle) posed per frame from its robot
        self.geometry: dict[str, dict] = {}  # id -> the live geometry drawn
        self._unposed: set[str] = set()  # redrawn: pose their movers at the next update_poses
        self._drawn = 0
        world = rig.scene.world
        for cs in rig.scene.constraints:
            self.zone[cs.id] = cs.zone
            self.state[cs.id] = "inactive" if cs.enabled else "disabled"
            self.geometry[cs.id] = cs.geometry(world)
            self._draw_constraint(cs.id, rig.shapes[cs.id])

    def _draw_constraint(self, cid: str, shapes) -> None:
        col = COLORS[self.state[cid]]
        self._drawn += 1  # fresh scene names: a redrawn shape never reuses a removed node's name
        self.tinted[cid], self.movers[cid] = [], []
        for k, shape in enumerate(shapes):
            self.tinted[cid] += self._draw(shape, f"{self.root}/{cid}/{self._drawn}_{k}", col, self.movers[cid])

    def update_geometry(self, constraints) -> int:
        """Draw again the constraints whose live geometry changed; returns how many."""
        changed = 0
        specs = {cs.id: cs for cs in self.rig.scene.constraints}
        for c in constraints:
            if not c.geometry or c.geometry == self.geometry.get(c.id):
                continue
            for h in self.tinted.pop(c.id, []):
                h.remove()
            shapes = specs[c.id].edited(self.rig.scene.world, dict(c.geometry)).shapes(self.rig)
            self._draw_constraint(c.id, shapes)
            self.geometry[c.id] = dict(c.geometry)
            self._unposed.add(c.id)
            changed += 1
        return changed

    def _draw(self, shape, name: str, col, movers: list) -> list:
        scene = self.scene
        if isinstance(shape, ToolCapsule):
            m = trimesh.creation.capsule(height=shape.length, radius=shape.radius, count=[16, 16])
            h = _mesh(scene, name, m, col, opacity=0.35)
            movers.append((shape, h))
            return [h]
        if isinstance(shape, TipBall):
            h = scene.add_icosphere(name, radius=shape.radius, color=col, opacity=0.3)
            movers.append((shape, h))
            return [h]
        if isinstance(shape, Sphere):
            return [scene.add_icosphere(name, radius=shape.radius, color=col, opacity=0.25, position=shape.center)]
        if isinstance(shape, BoxEdges):
            return [scene.add_line_segments(name, box_edges(shape.center, shape.half_extents, shape.R), col,
                                            thickness=0.0008)]
        if isinstance(shape, PlaneQuad):
            n, p = np.asarray(shape.normal), np.asarray(shape.point)
            wxyz = tuple(quaternion_from_matrix(frame_from_z(n)))
            sx, sy = 0.5 * shape.size[0], 0.5 * shape.size[1]
            quad = np.array([[-sx, -sy, 0], [sx, -sy, 0], [sx, sy, 0], [-sx, sy, 0]], np.float32)
            h = scene.add_mesh_simple(f"{name}/plane", quad, np.array([[0, 1, 2], [0, 2, 3]], np.uint32), color=col,
                                      opacity=0.22, side="double", position=tuple(p + 0.0004 * n), wxyz=wxyz)
            arrow = scene.add_arrows(f"{name}/normal", np.array([[[0, 0, 0], [0, 0, 0.012]]], np.float32), col,
                                     shaft_radius=0.0004, head_radius=0.0012, head_length=0.003, wxyz=wxyz,
                                     position=tuple(p))
            movers.append((shape, arrow))
            return [h, arrow]
        raise TypeError(f"no drawing for shape {type(shape).__name__}")

    def update_states(self, constraints) -> int:
        """Recolour constraints whose state changed; returns how many changed."""
        changed = 0
        for c in constraints:
            st = constraint_state(c, self.zone.get(c.id, "restricted"))
            if st == self.state.get(c.id):
                continue
            changed += 1
            for h in self.tinted.get(c.id, []):
                if hasattr(h, "colors"):  # arrows, line segments: one colour per element
                    h.colors = np.broadcast_to(np.array(COLORS[st], np.uint8), np.shape(h.colors)).copy()
                else:
                    h.color = COLORS[st]
            self.state[c.id] = st  # after the colours: a reader of the state sees them sent
        return changed

    def update_poses(self, visuals, tips: list[np.ndarray], moved: list[bool]) -> None:
        """Pose the moving shapes of robots that moved, and of constraints drawn again
        (visuals: RobotVisual per robot)."""
        fresh, self._unposed = self._unposed, set()
        for cid, movers in self.movers.items():
            for shape, h in movers:
                if moved[shape.robot] or cid in fresh:
                    self._pose(shape, h, visuals, tips)

    @staticmethod
    def _pose(shape, h, visuals, tips) -> None:
        i = shape.robot
        if isinstance(shape, ToolCapsule):
            a, b = visuals[i].shaft()
            if shape.segment == "wrist":  # shaft end b -> tip
                a, b = b, np.asarray(tips[i], float)
            set_pose(h, 0.5 * (a + b), quaternion_from_matrix(frame_from_z(b - a)))
        elif isinstance(shape, TipBall):
            set_pose(h, tips[i])
        else:  # PlaneQuad: the normal arrow at the tip's foot on the plane
            n, p, t = np.asarray(shape.normal), np.asarray(shape.point), np.asarray(tips[i], float)
            set_pose(h, t - float(n @ (t - p)) * n)

    def remove(self) -> None:
        for hs in self.tinted.values():
            for h in hs:
                h.remove()
        self.tinted.clear()
        self.movers.clear()
