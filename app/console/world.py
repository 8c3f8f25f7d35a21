"""World geometry and constraint primitives of a scene, drawn once and recoloured by state.

Static geometry (board, pegs, bodies, entry points, plane quads, cuboid edges) is
sent once. Per frame only what changed is sent: the pose of a shaft's or tip's
safety volume when its robot moved, a colour when a constraint changed state,
the normal arrow of a tip-plane constraint under its tool.

States, from the snapshot's constraint report (distance d, safe distance d_safe):
margin = d - d_safe in a restricted zone (eq. 4), d_safe - d in a safe zone (eq. 5);
disabled -> grey, margin < 0 (violated) -> red, margin < max(d_safe, ACTIVE_BAND)
(d within about twice the safe distance) -> amber, else neutral.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
import viser

from controller.dq import quaternion_from_matrix, rotation_matrix

from .console_urdf import set_pose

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


def constraint_margin(c: dict, zone: str) -> float | None:
    """Signed distance to the limit (m; < 0 violated) of one snapshot constraint entry."""
    d = c.get("distance")
    if d is None:
        return None
    ds = float(c.get("safe_distance") or 0.0)
    if c.get("kind") == "joint-limits":
        return float(d)
    return (ds - d) if zone == "safe" else (d - ds)


def constraint_state(c: dict, zone: str) -> str:
    if not c.get("enabled", True):
        return "disabled"
    if float(c.get("violation") or 0.0) > 1e-6:
        return "violated"
    m = constraint_margin(c, zone)
    if m is None:
        return "inactive"
    if m < 0.0:
        return "violated"
    if m < max(float(c.get("safe_distance") or 0.0), ACTIVE_BAND):
        return "active"
    return "inactive"


def _frame_from_z(z: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit vector z (scalar math: per-frame path)."""
    zx, zy, zz = (float(v) for v in z)
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    zx, zy, zz = zx / n, zy / n, zz / n
    if abs(zy) < 0.9:  # x = e_y cross z
        xx, xy, xz = zz, 0.0, -zx
    else:  # x = e_x cross z
        xx, xy, xz = 0.0, -zz, zy
    m = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / m, xy / m, xz / m
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return np.array([[xx, yx, zx], [xy, yy, zy], [xz, yz, zz]])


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
    """Board, pegs, planes, boxes, entry points and bodies of ``scene.world`` (static)."""

    def __init__(self, scene: viser.SceneApi, sc, root: str = "/world"):
        w = sc.world
        self.board_top = None
        if w.board is not None:
            b = w.board
            _mesh(scene, f"{root}/board", trimesh.creation.box(extents=b.size), BOARD_COLOR, position=tuple(b.center))
            top = b.center[2] + 0.5 * b.size[2]
            self.board_top = top
            pegs = [trimesh.creation.cylinder(radius=0.5 * b.peg_diameter, height=b.peg_height,
                                              transform=trimesh.transformations.translation_matrix(
                                                  [b.center[0] + x, b.center[1] + y, top + 0.5 * b.peg_height]))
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
                                    (120, 120, 120), thickness=0.0006)


class ConstraintVisuals:
    """One visual per constraint primitive, coloured by state; see the module docstring."""

    def __init__(self, scene: viser.SceneApi, session, root: str = "/constraints"):
        self.scene = scene
        sc, w = session.scene, session.scene.world
        self.zone: dict[str, str] = {}
        self.state: dict[str, str] = {}
        self.tinted: dict[str, list] = {}  # id -> handles whose .color shows the state
        self.movers: list[tuple] = []  # (kind, handle, robot index, extra) posed per frame
        objs = {c.id: c for c in session.constraints}
        for cs in sc.constraints:
            cid, kind = cs.id, cs.kind
            obj = objs.get(cid)
            self.zone[cid] = getattr(obj, "zone", None) or cs.zone or "restricted"
            idx = [sc.robot_index(r) for r in cs.robots]
            handles: list = []
            col = COLORS["inactive"] if cs.enabled else COLORS["disabled"]
            base = f"{root}/{cid}"
            if kind == "shaft-shaft":
                for i, seg in zip(idx, cs.segments or ("shaft", "shaft")):
                    r = session.robots[i]
                    # the wrist's length changes with the wrist joints: its capsule is sized at home
                    L = r.shaft_length if seg == "shaft" else r.wrist_length(r.q_home_scene)
                    m = trimesh.creation.capsule(height=L, radius=max(0.5 * cs.d_safe, 1e-4), count=[16, 16])
                    h = _mesh(scene, f"{base}/r{i}", m, col, opacity=0.35)
                    handles.append(h)
                    self.movers.append((seg, h, i, None))
            elif kind == "tip-tip":
                for i in idx:
                    h = scene.add_icosphere(f"{base}/r{i}", radius=max(0.5 * cs.d_safe, 1e-4), color=col, opacity=0.3)
                    handles.append(h)
                    self.movers.append(("tip", h, i, None))
            elif kind == "tip-plane":
                n, p, size = self._plane(sc, cs)
                R = _frame_from_z(n)
                quad = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float) * [0.5 * size[0], 0.5 * size[1], 0]
                h = scene.add_mesh_simple(f"{base}/plane", quad.astype(np.float32), np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
                                          color=col, opacity=0.22, side="double", position=tuple(p + 0.0004 * n),
                                          wxyz=tuple(quaternion_from_matrix(R)))
                arrow = scene.add_arrows(f"{base}/normal", np.array([[[0, 0, 0], [0, 0, 0.012]]], np.float32), col,
                                         shaft_radius=0.0004, head_radius=0.0012, head_length=0.003,
                                         wxyz=tuple(quaternion_from_matrix(R)), position=tuple(p))
                handles += [h, arrow]
                self.movers.append(("plane", arrow, idx[0], (n, p)))
            elif kind == "entry-sphere":
                p = np.asarray(w.entry_points[cs.entry_point], float)
                h = scene.add_icosphere(f"{base}/sphere", radius=cs.d_safe, color=col, opacity=0.25, position=tuple(p))
                handles.append(h)
            elif kind == "workspace-cuboid":
                b = w.boxes[cs.box]
                edges = box_edges(b.center, b.half_extents, rotation_matrix(np.asarray(b.wxyz)))
                h = scene.add_line_segments(f"{base}/edges", edges, col, thickness=0.0008)
                handles.append(h)
            self.tinted[cid] = handles
            self.state[cid] = "inactive" if cs.enabled else "disabled"

    @staticmethod
    def _plane(sc, cs):
        w = sc.world
        if cs.plane == "board" and cs.plane not in w.planes:
            b = w.board
            n = np.array([0.0, 0.0, 1.0])
            p = np.array([b.center[0], b.center[1], b.center[2] + 0.5 * b.size[2]])
            return n, p, (b.size[0] * 1.2, b.size[1] * 1.2)
        pl = w.planes[cs.plane]
        n = np.asarray(pl.normal, float)
        return n / np.linalg.norm(n), np.asarray(pl.point, float), (0.2, 0.2)

    def update_states(self, constraints: list[dict]) -> int:
        """Recolour constraints whose state changed; returns how many changed."""
        changed = 0
        for c in constraints:
            cid = c["id"]
            st = constraint_state(c, self.zone.get(cid, "restricted"))
            if st != self.state.get(cid):
                self.state[cid] = st
                changed += 1
                for h in self.tinted.get(cid, []):
                    if hasattr(h, "colors"):  # arrows, line segments: one colour per element
                        h.colors = np.broadcast_to(np.array(COLORS[st], np.uint8), np.shape(h.colors)).copy()
                    else:
                        h.color = COLORS[st]
        return changed

    def update_poses(self, visuals, tips: list[np.ndarray], moved: list[bool]) -> None:
        """Pose the moving volumes of robots that moved (visuals: RobotVisual per robot)."""
        for kind, h, i, extra in self.movers:
            if not moved[i]:
                continue
            if kind == "shaft":
                a, b = visuals[i].shaft()
                set_pose(h, 0.5 * (a + b), quaternion_from_matrix(_frame_from_z(b - a)))
            elif kind == "wrist":  # shaft end b -> tip
                _, b = visuals[i].shaft()
                t = np.asarray(tips[i], float)
                set_pose(h, 0.5 * (b + t), quaternion_from_matrix(_frame_from_z(t - b)))
            elif kind == "tip":
                set_pose(h, tips[i])
            elif kind == "plane":
                n, p = extra
                t = np.asarray(tips[i], float)
                set_pose(h, t - float(n @ (t - p)) * n)  # the tip's foot on the plane

    def remove(self) -> None:
        for hs in self.tinted.values():
            for h in hs:
                h.remove()
        self.tinted.clear()
        self.movers.clear()
