"""A robot's URDF visuals in viser, posed by a small forward-kinematics pass of its own.

Every millisecond the render thread spends in Python is taken from the threads it shares the
GIL with, and yourdfpy's scene graph (``viser.extras.ViserUrdf.update_cfg``) walks far more
than the links that moved. Here each link is one flat scene node ``<root>/<link>`` holding
its meshes; a frame is

    T_world_link = T_world_base  prod_j  origin_j  motion_j(q_j)

(revolute: rotation about the joint axis; prismatic: translation along it; mimic joints:
multiplier * q + offset), and a node is sent only when its pose moved by more than
``POSITION_TOL`` / ``ROTATION_TOL``. The same pass gives the world pose of any link, e.g.
the tool shaft for its safety capsule. When the robot's pinocchio model (QP joints, display
joints locked at 0) can pose every shown link, a private pinocchio Data does it instead, and
the links that the display joints move (the jaws: ``update(q, jaw)``) are posed on top of it
by the same product over their joints; ``forward`` is the general path and the reference the
tests hold the fast one against. BENCHMARKS.md has the cost of a frame.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import trimesh
import viser
import yourdfpy
from viser import _messages as _viser_messages

from controller.dq import quaternion_from_matrix
from robots.meshes import link_meshes

POSITION_TOL = 1e-5  # m: smaller moves of a link are not sent
ROTATION_TOL = 1e-4  # max |delta R| entry (~0.006 deg)


def set_pose(handle, position=None, wxyz=None) -> None:
    """Set a scene node's pose without viser's per-call ``np.allclose`` comparison.

    The caller has already decided that the pose changed. Uses the handle's queue
    (viser 1.1 internals) and falls back to the public setters if they are absent.
    """
    impl = getattr(handle, "_impl", None)
    queue = getattr(getattr(impl, "api", None), "_queue_scene_message", None)
    if queue is None or getattr(impl, "removed", False) or not hasattr(_viser_messages, "SetPositionMessage"):
        if position is not None:
            handle.position = position
        if wxyz is not None:
            handle.wxyz = wxyz
        return
    if position is not None:
        p = tuple(float(x) for x in position)
        impl.position[:] = p
        queue(_viser_messages.SetPositionMessage(impl.name, p))
    if wxyz is not None:
        r = tuple(float(x) for x in wxyz)
        impl.wxyz[:] = r
        queue(_viser_messages.SetOrientationMessage(impl.name, r))


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array([
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ])


def frame_from_z(z: np.ndarray) -> np.ndarray:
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



def _value(values: dict[str, float], name: str, mimic) -> float:
    """A joint's value: its own, or multiplier * its leader's + offset for a mimic joint."""
    return mimic[1] * values.get(mimic[0], 0.0) + mimic[2] if mimic is not None else values.get(name, 0.0)


def _joint_transform(origin: np.ndarray, jtype: str, axis: np.ndarray, q: float) -> np.ndarray:
    """origin * motion(q): a rotation about ``axis`` (revolute, continuous) or a translation along it."""
    if q == 0.0 or jtype not in ("revolute", "continuous", "prismatic"):
        return origin
    M = np.eye(4)
    if jtype == "prismatic":
        M[:3, 3] = axis * q
    else:
        M[:3, :3] = _axis_angle(axis, q)
    return origin @ M


class RobotVisual:
    """The visual model of one Robot under ``root`` (e.g. ``/robots/psm_left``)."""

    def __init__(self, scene: viser.SceneApi, robot, root: str, q: np.ndarray | None = None,
                 color: tuple[int, int, int] | None = None, opacity: float | None = None):
        """Draw ``robot`` under ``root`` at QP joints q (default its model's q_home), in its meshes'
        colours or ``color``; ``opacity`` < 1 draws it translucent (a ghost), None opaque."""
        self.robot = robot
        self.root = root
        urdf: yourdfpy.URDF = robot.urdf
        self._base = robot.base_T.copy()
        # joints in topological order (parents first), with mimic resolved later
        joints = list(urdf.joint_map.values())
        children = {j.child for j in joints}
        roots = [name for name in urdf.link_map if name not in children]
        self.root_link = roots[0] if roots else urdf.base_link
        order, known = [], {self.root_link}
        pending = joints[:]
        while pending:
            progressed = False
            for j in list(pending):
                if j.parent in known:
                    order.append(j)
                    known.add(j.child)
                    pending.remove(j)
                    progressed = True
            if not progressed:  # disconnected joints: append as they are
                order.extend(pending)
                break
        self._joints = [
            (j.name, j.parent, j.child, j.type,
             np.asarray(j.origin if j.origin is not None else np.eye(4), float),
             np.asarray(j.axis if j.axis is not None else [1.0, 0.0, 0.0], float),
             (j.mimic.joint, float(j.mimic.multiplier or 1.0), float(j.mimic.offset or 0.0)) if j.mimic else None)
            for j in order
        ]
        self.links = [self.root_link] + [j[2] for j in self._joints]
        self.handles: dict[str, viser.FrameHandle] = {}
        self.meshes: list = []  # every mesh's handle (its colour can be set)
        self._sent: dict[str, np.ndarray] = {}  # last sent world pose per link
        self._last_q: np.ndarray | None = None
        self._last_jaw: float | None = None
        self.world: dict[str, np.ndarray] = {}
        self._display_chain = self._display_joints()
        self._add_nodes(scene, urdf, robot.q_home if q is None else q, color, opacity)
        self._names = list(self.handles)
        self._handle_list = [self.handles[n] for n in self._names]
        self._sent_stack = np.stack([self._sent[n] for n in self._names]) if self._names else np.zeros((0, 4, 4))
        self._pin = self._pinocchio_frames()

    def _display_joints(self) -> list[tuple]:
        """The joints the display joints move (the jaw and the joints that mimic it), parents first."""
        moved = set(self.robot.display_joints)
        out = []
        for j in self._joints:
            name, mimic = j[0], j[6]
            if name in moved or (mimic is not None and mimic[0] in moved):
                moved.add(name)
                out.append(j)
        return out

    def _link_meshes(self, urdf: yourdfpy.URDF) -> dict[str, list[tuple[trimesh.Trimesh, tuple | None]]]:
        """link -> [(mesh in the link frame, RGB or None: the mesh's own)]: the URDF's primitives
        (yourdfpy's scene) and its mesh files (``robots.meshes``: simplified, cached on disk)."""
        meshes: dict[str, list[tuple[trimesh.Trimesh, tuple | None]]] = {}
        sg = urdf.scene
        if sg is not None:
            for gname, mesh in sg.geometry.items():
                link = sg.graph.transforms.parents.get(gname)
                if link is None:
                    continue
                T, _ = sg.graph.get(frame_to=gname, frame_from=link)
                m = mesh.copy()
                m.apply_transform(T)
                meshes.setdefault(link, []).append((m, None))
        for link, parts in link_meshes(self.robot).items():
            for T, part in parts:
                m = trimesh.Trimesh(part.vertices, part.faces, process=False)
                m.apply_transform(T)
                meshes.setdefault(link, []).append((m, part.rgba[:3]))
        return meshes

    def _add_nodes(self, scene, urdf: yourdfpy.URDF, q: np.ndarray, color, opacity: float | None) -> None:
        meshes = self._link_meshes(urdf)
        world = self.forward(self.robot.display_vector(q))
        # a link hung on a fixed joint moves with its parent: its meshes join the parent's node
        # (one pose message less per frame); the links the display joints move (jaws) keep their own
        parent_of = {child: parent for _, parent, child, jtype, *_ in self._joints if jtype == "fixed"}
        for link in list(meshes):
            node = link
            while node in parent_of:
                node = parent_of[node]
            if node != link:
                T_node_link = np.linalg.inv(world[node]) @ world[link]
                for m, rgb in meshes.pop(link):
                    m.apply_transform(T_node_link)
                    meshes.setdefault(node, []).append((m, rgb))
        for link in self.links:
            if not meshes.get(link):
                continue  # nothing to show: no node, nothing to send
            T = world[link]
            pos, wxyz = T[:3, 3].copy(), quaternion_from_matrix(T[:3, :3])
            self.handles[link] = scene.add_frame(f"{self.root}/{link}", show_axes=False, position=pos, wxyz=wxyz)
            self._sent[link] = T
            for k, (m, own) in enumerate(meshes.get(link, [])):
                rgb = color or own
                if rgb is None:
                    try:
                        rgb = tuple(int(c) for c in m.visual.main_color[:3])
                    except Exception:  # noqa: BLE001 - a mesh without colour
                        rgb = (180, 180, 190)
                self.meshes.append(scene.add_mesh_simple(f"{self.root}/{link}/g{k}", np.asarray(m.vertices, np.float32),
                                                         np.asarray(m.faces, np.uint32),
                                                         color=tuple(int(c) for c in rgb), opacity=opacity,
                                                         cast_shadow=opacity is None))

    def _pinocchio_frames(self):
        """(data, [(link, frame id)]) to pose the links with the robot's own pinocchio model
        (about 10 x faster than ``forward``), or None when that model cannot show them:
        a link missing from it, or display joints whose shown value is not the 0 at which
        the QP model locks them."""
        robot, model = self.robot, getattr(self.robot, "model", None)
        if model is None:
            return None
        moved = {child for _, _, child, *_ in self._display_chain}  # posed by _pose_display
        roots = [parent for _, parent, *_ in self._display_chain if parent not in moved]
        links = list(dict.fromkeys(self._names + [robot.shaft_frame, robot.tip_frame] + roots))
        if not all(model.existFrame(link) for link in links):
            return None
        if any(m is not None and m[2] != 0.0 for *_, m in self._joints):
            return None
        return model.createData(), [(link, model.getFrameId(link)) for link in links]

    def _poses(self, q: np.ndarray, jaw: float | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """World poses (stack in node order, and by link) at QP joints q and jaw value ``jaw``
        (None: the display joints' default)."""
        if self._pin is not None:
            data, fids = self._pin
            pin.framesForwardKinematics(self.robot.model, data, q)  # own Data: safe beside the control loop
            world = {link: data.oMf[fid].homogeneous for link, fid in fids}
            if self._display_chain:
                self._pose_display(world, self.robot.display_cfg(q, self._jaw_cfg(jaw)))
            self.world = world
        else:
            world = self.forward(self.robot.display_vector(q, self._jaw_cfg(jaw)))
        W = np.stack([world[link] for link in self._names]) if self._names else np.zeros((0, 4, 4))
        return W, world

    def _jaw_cfg(self, jaw: float | None) -> dict[str, float] | None:
        return None if jaw is None or not self.robot.display_joints else {self.robot.display_joints[0]: float(jaw)}

    def _pose_display(self, world: dict[str, np.ndarray], values: dict[str, float]) -> None:
        """The links the display joints move, from their parents' poses in ``world``."""
        for name, parent, child, jtype, origin, axis, mimic in self._display_chain:
            world[child] = world[parent] @ _joint_transform(origin, jtype, axis, _value(values, name, mimic))

    def forward(self, cfg: np.ndarray) -> dict[str, np.ndarray]:
        """World 4 x 4 pose of every link for a visual configuration (yourdfpy actuated order)."""
        values = dict(zip(self.robot.visual_joint_names, np.asarray(cfg, float).tolist()))
        out = {self.root_link: self._base}
        for name, parent, child, jtype, origin, axis, mimic in self._joints:
            out[child] = out.get(parent, self._base) @ _joint_transform(origin, jtype, axis,
                                                                        _value(values, name, mimic))
        self.world = out
        return out

    def update(self, q, jaw: float | None = None) -> bool:
        """Pose the links for QP joints q and the jaw's value (rad; None: its default); send only
        what moved. True when anything was sent."""
        q = np.asarray(q, float)
        if self._last_q is not None and np.array_equal(q, self._last_q) and jaw == self._last_jaw:
            return False
        self._last_q, self._last_jaw = q, jaw
        W, _ = self._poses(q, jaw)
        S = self._sent_stack
        moved = (np.abs(W[:, :3, 3] - S[:, :3, 3]).max(axis=1) > POSITION_TOL) | (
            np.abs(W[:, :3, :3] - S[:, :3, :3]).max(axis=(1, 2)) > ROTATION_TOL)
        for k in np.flatnonzero(moved).tolist():
            set_pose(self._handle_list[k], W[k, :3, 3], quaternion_from_matrix(W[k, :3, :3]))
            S[k] = W[k]
        return True

    def shaft(self) -> tuple[np.ndarray, np.ndarray]:
        """World ends (a, b) of the tool shaft at the last posed configuration (m)."""
        T = self.world[self.robot.shaft_frame]
        ax = self.robot.shaft_axis
        s_a, s_b = self.robot.shaft_ends
        sign = math.copysign(1.0, s_b - s_a)  # shaft_axis already carries the a -> b sign
        a_local = ax * sign * s_a
        b_local = ax * sign * s_b
        R, t = T[:3, :3], T[:3, 3]
        return R @ a_local + t, R @ b_local + t

    def remove(self) -> None:
        for h in self.handles.values():
            h.remove()
        self.handles.clear()


TOOL_COLOR = (60, 62, 70)
TIP_COLOR = (255, 140, 0)


class ToolVisual:
    """The tool a scene declares for a URDF robot, drawn over its meshes: the shaft a -> b as a
    cylinder of the tool's radius and the tip as a ball (what the constraints act on)."""

    def __init__(self, scene: viser.SceneApi, root: str, radius: float, length: float):
        m = trimesh.creation.cylinder(radius=radius, height=length, sections=20)
        self.shaft = scene.add_mesh_simple(f"{root}/shaft", np.asarray(m.vertices, np.float32),
                                           np.asarray(m.faces, np.uint32), color=TOOL_COLOR)
        self.tip = scene.add_icosphere(f"{root}/tip", radius=max(1.2 * radius, 0.0015), color=TIP_COLOR)
        self._sent: tuple | None = None

    def update(self, a, b, tip) -> None:
        """Pose the shaft on a -> b and the ball at the tip (m, world)."""
        key = (tuple(a), tuple(b), tuple(tip))
        if key == self._sent:
            return
        self._sent = key
        a, b = np.asarray(a, float), np.asarray(b, float)
        z = b - a
        n = float(np.linalg.norm(z))
        R = np.eye(3) if n < 1e-12 else frame_from_z(z)
        set_pose(self.shaft, 0.5 * (a + b), quaternion_from_matrix(R))
        set_pose(self.tip, np.asarray(tip, float))
