"""The Robot type: pinocchio kinematics of one arm and its tool, per control step.

A Robot wraps two views of one URDF file: a pinocchio model of the QP joints
(kinematics) and a yourdfpy URDF (visuals, including display-only joints such as a
jaw). Per step, ``Robot.kinematics(q)`` runs one forward-kinematics pass and returns
the primitives the controller needs, in world coordinates (SI units):

* tool tip: position t (m), rotation r (unit quaternion wxyz), their Jacobians
  J_t (3 x n) and J_r (4 x n), the rotation matrix and the 6 x n LOCAL_WORLD_ALIGNED
  frame Jacobian J6 (rows 0:3 linear velocity m/s, rows 3:6 angular velocity rad/s);
* tool shaft: a ``Segment`` a -> b (b at the tool-tip side) with the Pluecker line
  l + eps m (m = a x l) through it and J_l, J_m (3 x n each);
* extra named frames: (t, R, J6).

The formulas are those of ``controller.primitives`` (the tests check this module
against them and against finite differences). Because this runs every control
period, they are evaluated in one compiled kernel (``robots._kernel``) from the
WORLD Jacobian [J_vO; J_w] of all joints (J_vO: velocity of the body point at the
world origin), keeping for each frame the columns of the joints that carry it:

* point p on a link: J_p = J_vO - S(p) J_w (``point_jacobian``);
* J_r = (1/2) H-4(r)[:, 1:] J_w (``rotation_jacobian``);
* line l + eps m: l_dot = w x l, m_dot = v_O x l + w x m, so J_l = -S(l) J_w and
  J_m = -S(l) J_vO - S(m) J_w (equal to ``line_from_frame`` and to
  ``segment_from_points`` for the rigid shaft);

so the shaft rows have zero columns for the joints between the shaft link and the tip.

The base pose is folded into the model (the placement of the joints and frames
attached to the universe), so it costs nothing per step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import yourdfpy

from controller.dq import Array, quaternion_from_matrix, rotation_matrix
from controller.primitives import Line, Point, Rotation, Segment

from ._kernel import ROWS, VALUES, tool_kinematics
from .loading import RobotModelError, check_home, frame_id, load_models, unit_axis

__all__ = ["Robot", "RobotKinematics", "RobotModelError", "FrameSpec"]

FrameSpec = str | tuple[str, str, Sequence[float]]
"""An extra frame: an existing frame name, or (name, parent frame, offset xyz in m)."""

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_EMPTY: Mapping[str, tuple[Array, Array, Array]] = MappingProxyType({})
_new = tuple.__new__  # NamedTuple construction without the keyword-argument wrapper


class RobotKinematics(NamedTuple):
    """Everything the controller needs from one robot at one configuration (world, SI)."""

    q: Array
    """Joint positions (n,), rad or m (a copy)."""
    tip: Point
    """Tool-tip position t (3,) m and J_t (3 x n)."""
    rotation: Rotation
    """Tool-tip rotation r (4,) wxyz (w >= 0) and J_r (4 x n): vec4 r_dot = J_r q_dot."""
    tip_R: Array
    """Tool-tip rotation matrix (3 x 3)."""
    J6_tip: Array
    """LOCAL_WORLD_ALIGNED Jacobian of the tool tip (6 x n): [v; w] = J6 q_dot."""
    shaft: Segment
    """Tool shaft a -> b (b at the tip side) and its line directed a -> b."""
    frames: Mapping[str, tuple[Array, Array, Array]]
    """Extra named frames: name -> (t (3,), R (3 x 3), J6 (6 x n))."""


class Robot:
    """One robot arm with a tool: QP joints, limits, tool tip, shaft, visuals, base pose.

    Build with ``Robot.from_urdf`` (or ``robots.psm()`` / ``robots.smartarm()``).
    Attributes: ``name``, ``urdf_path``, ``model`` / ``data`` (pinocchio, QP joints
    only), ``urdf`` (yourdfpy, all joints), ``joint_names`` (QP order), ``n``,
    ``q_min`` / ``q_max`` (rad or m), ``qd_max`` (rad/s or m/s), ``q_home``,
    ``forceps_mask`` (bool, n), ``display_joints``, ``tip_frame``, ``shaft_frame``,
    ``shaft_axis`` (unit, shaft-frame coordinates, a -> b), ``shaft_ends`` (m along
    ``shaft_axis`` as declared), ``frame_names``.

    Not thread-safe: ``kinematics`` and ``frame_pose`` share one pinocchio Data, so
    call them from one thread (the control loop); ``display_cfg`` is safe anywhere.
    """

    def __init__(
        self,
        urdf_path: str | Path,
        tip_frame: str,
        shaft_frame: str,
        shaft_axis: str | Sequence[float],
        shaft_ends: tuple[float, float],
        q_home: Sequence[float] | None = None,
        forceps_joints: Sequence[str] = (),
        display_joints: Sequence[str] = (),
        frames: Sequence[FrameSpec] = (),
        name: str | None = None,
        base: tuple[Sequence[float], Sequence[float]] | None = None,
    ) -> None:
        path = Path(urdf_path)
        self.urdf_path = path
        self.display_joints = tuple(display_joints)
        _, model, urdf, _ = load_models(path, self.display_joints)
        self.urdf: yourdfpy.URDF = urdf
        self.name = name or model.name or path.stem
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.n = int(model.nq)
        self.q_min = _frozen(model.lowerPositionLimit)
        self.q_max = _frozen(model.upperPositionLimit)
        self.qd_max = _frozen(model.velocityLimit)
        for j, lo, hi, vd in zip(self.joint_names, self.q_min, self.q_max, self.qd_max):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise RobotModelError(f"joint {j!r} of {path} has limits [{lo:g}, {hi:g}]: need finite lower < upper")
            if not (math.isfinite(vd) and vd > 0.0):
                raise RobotModelError(f"joint {j!r} of {path} has velocity limit {vd:g}: need a finite value > 0")
        unknown = [j for j in forceps_joints if j not in self.joint_names]
        if unknown:
            raise RobotModelError(f"forceps joints {unknown} are not QP joints of {path}; QP joints: {list(self.joint_names)}")
        self.forceps_mask = np.array([j in forceps_joints for j in self.joint_names], dtype=bool)
        self.forceps_mask.flags.writeable = False
        self.q_home = _frozen(check_home(q_home, self.joint_names, self.q_min, self.q_max, path))

        # tool tip, shaft end a (a frame added on the shaft link; b = a + L l) and extra frames
        self.tip_frame, self.shaft_frame = tip_frame, shaft_frame
        self._fid_tip = frame_id(model, path, tip_frame, "tip")
        sid = frame_id(model, path, shaft_frame, "shaft")
        s_a, s_b = (float(s) for s in shaft_ends)
        if not (math.isfinite(s_a) and math.isfinite(s_b) and abs(s_b - s_a) > 1e-6):
            raise RobotModelError(f"shaft_ends {shaft_ends!r} for {path}: need two finite offsets (m) that differ")
        axis = unit_axis(shaft_axis, path)
        self.shaft_ends = (s_a, s_b)
        self.shaft_axis = axis * math.copysign(1.0, s_b - s_a)
        self.shaft_length = abs(s_b - s_a)
        self._fid_a = self._add_frame(model, f"{self.name}::shaft_a", sid, axis * s_a)
        self._q_shape = (self.n,)
        self._tip_joint = model.frames[self._fid_tip].parentJoint
        shaft_joint = model.frames[sid].parentJoint
        if shaft_joint not in list(model.supports[self._tip_joint]):
            raise RobotModelError(
                f"shaft frame {shaft_frame!r} of {path} is not on the kinematic chain of tip frame "
                f"{tip_frame!r}: the shaft must be carried by a link between the base and the tip"
            )
        self._params = np.concatenate(  # constant kernel parameters, see robots._kernel
            [self.shaft_axis, [self.shaft_length], self._columns(model, self._tip_joint), self._columns(model, shaft_joint)]
        )
        self._extra: list[tuple[str, int]] = []
        for spec in frames:
            if isinstance(spec, str):
                self._extra.append((spec, frame_id(model, path, spec, "extra")))
            else:
                fname, parent, offset = spec
                pid = frame_id(model, path, parent, f"parent of extra frame {fname!r}:")
                self._extra.append((fname, self._add_frame(model, f"{self.name}::{fname}", pid, np.asarray(offset, float))))
        self.frame_names = tuple(f for f, _ in self._extra)
        self.model, self.data = model, model.createData()

        # base pose: placements of what hangs from the universe, kept for set_base
        self._root_joints = [(j, pin.SE3(model.jointPlacements[j])) for j in range(1, model.njoints) if model.parents[j] == 0]
        self._root_frames = [(i, pin.SE3(f.placement)) for i, f in enumerate(model.frames) if f.parentJoint == 0]
        self.base_position = np.zeros(3)
        self.base_wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        if base is not None:
            self.set_base(*base)
        self._check_shaft_direction(path)

    @classmethod
    def from_urdf(cls, path: str | Path, *args, **kwargs) -> Robot:
        """Declare any URDF as a Robot (the arguments of ``Robot``).

        tip_frame: link or frame of the tool tip. shaft_frame: link whose local
        ``shaft_axis`` ('x', '-z', or a 3-vector) is the shaft direction; the shaft
        segment runs from shaft_ends[0] to shaft_ends[1] (m along that axis from the
        frame origin), the second end on the tool-tip side. forceps_joints: QP joints
        of the forceps (Lambda_F). display_joints: joints kept out of the QP (jaws);
        joints mimicking them follow. frames: extra frames to report per step.
        base: (position m, wxyz) of the model origin in the world.
        """
        return cls(path, *args, **kwargs)

    @staticmethod
    def _columns(model: pin.Model, joint: int) -> Array:
        """1.0 per velocity column whose joint supports (moves) ``joint``, else 0.0."""
        cols = np.zeros(model.nv)
        for j in model.supports[joint]:
            if j != 0:
                cols[model.idx_vs[j]] = 1.0
        return cols

    @staticmethod
    def _add_frame(model: pin.Model, name: str, parent: int, offset: np.ndarray) -> int:
        f = model.frames[parent]
        placement = f.placement * pin.SE3(np.eye(3), np.asarray(offset, dtype=float))
        return model.addFrame(pin.Frame(name, f.parentJoint, parent, placement, pin.FrameType.OP_FRAME))

    def _check_shaft_direction(self, path: Path) -> None:
        k = self.kinematics(self.q_home)
        if np.linalg.norm(k.shaft.b.t - k.tip.t) > np.linalg.norm(k.shaft.a.t - k.tip.t):
            raise RobotModelError(
                f"shaft_ends {self.shaft_ends} for {path}: the second end must be the tool-tip side "
                f"(at q_home it is farther from {self.tip_frame!r} than the first)"
            )

    # ------------------------------------------------------------------ base pose
    def set_base(self, position: Sequence[float], wxyz: Sequence[float]) -> None:
        """Place the model origin at ``position`` (m) with rotation ``wxyz`` in the world."""
        p = np.asarray(position, dtype=float).reshape(-1)
        r = np.asarray(wxyz, dtype=float).reshape(-1)
        if p.shape != (3,) or r.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(r))):
            raise RobotModelError(f"base of {self.name!r}: need position (3 finite numbers, m) and wxyz (4)")
        nr = float(np.linalg.norm(r))
        if nr < 1e-9:
            raise RobotModelError(f"base of {self.name!r}: wxyz {r.tolist()} is not a rotation (zero norm)")
        r = r / nr
        base = pin.SE3(rotation_matrix(r), p)
        for j, M in self._root_joints:
            self.model.jointPlacements[j] = base * M
        for i, M in self._root_frames:
            f = self.model.frames[i]
            f.placement = base * M
            self.model.frames[i] = f
        self.base_position, self.base_wxyz = p, r

    @property
    def base_T(self) -> Array:
        """4 x 4 pose of the model origin in the world."""
        T = np.eye(4)
        T[:3, :3] = rotation_matrix(self.base_wxyz)
        T[:3, 3] = self.base_position
        return T

    # ------------------------------------------------------------------ per step
    def kinematics(self, q: Array) -> RobotKinematics:
        """One FK pass at q (n,) -> tip, rotation, shaft and extra frames with Jacobians.

        Cost: one pinocchio ``computeJointJacobians`` (FK and the WORLD Jacobian of
        all joints), two frame placements (tip, shaft end a) and one compiled kernel
        (see the module docstring); about 17 us. Outputs are fresh arrays (views of
        one array owned by the result, and a copy of q).
        """
        q = np.array(q, dtype=float)  # our own copy: it is also the result's q
        if q.shape != self._q_shape:
            raise ValueError(f"q for {self.name!r} has shape {q.shape}; expected ({self.n},) in order {list(self.joint_names)}")
        model, data = self.model, self.data
        W = tool_kinematics(
            pin.computeJointJacobians(model, data, q),  # FK + WORLD Jacobian of all joints (a copy)
            pin.updateFramePlacement(model, data, self._fid_tip).homogeneous,
            pin.updateFramePlacement(model, data, self._fid_a).homogeneous,
            self._params,
        )
        V, J = W, W[VALUES:].reshape(ROWS, self.n)  # value offsets of VALUES index W directly
        tip = _new(Point, (V[0:3], J[0:3]))
        rotation = _new(Rotation, (V[3:7], J[6:10]))
        a = _new(Point, (V[7:10], J[10:13]))
        b = _new(Point, (V[10:13], J[13:16]))
        shaft = _new(Segment, (_new(Line, (V[13:16], V[16:19], J[16:19], J[19:22])), a, b))
        frames = self._frames() if self._extra else _EMPTY
        return _new(RobotKinematics, (q, tip, rotation, V[19:28].reshape(3, 3), J[0:6], shaft, frames))

    def _frames(self) -> Mapping[str, tuple[Array, Array, Array]]:
        model, data = self.model, self.data
        out = {}
        for name, fid in self._extra:
            J6 = pin.getFrameJacobian(model, data, fid, _LWA)
            H = pin.updateFramePlacement(model, data, fid).homogeneous
            out[name] = (H[:3, 3], H[:3, :3], J6)
        return MappingProxyType(out)

    def frame_pose(self, q: Array, frame: str) -> tuple[Array, Array]:
        """World position (m) and rotation matrix of any model frame at q (not for the hot path)."""
        fid = frame_id(self.model, self.urdf_path, frame, "requested")
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        H = pin.updateFramePlacement(self.model, self.data, fid).homogeneous
        return H[:3, 3], H[:3, :3]

    def tip_pose(self, q: Array) -> tuple[Array, Array]:
        """Tool-tip position (m) and rotation r (wxyz, w >= 0) at q."""
        t, R = self.frame_pose(q, self.model.frames[self._fid_tip].name)
        return t, quaternion_from_matrix(R)

    # ------------------------------------------------------------------ visuals
    @property
    def visual_joint_names(self) -> tuple[str, ...]:
        """Actuated joints of the visual model (yourdfpy order): QP joints and display joints."""
        return tuple(self.urdf.actuated_joint_names)

    def display_cfg(self, q: Array, extra: Mapping[str, float] | None = None) -> dict[str, float]:
        """Joint name -> value for the visual model: QP joints from q, display joints
        from ``extra`` (default 0 clipped into their limits)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ValueError(f"q for {self.name!r} has shape {q.shape}; expected ({self.n},)")
        cfg = dict(zip(self.joint_names, q.tolist()))
        extra = dict(extra or {})
        for j in self.display_joints:
            lim = self.urdf.joint_map[j].limit
            default = 0.0 if lim is None else min(max(0.0, lim.lower), lim.upper)
            cfg[j] = float(extra.pop(j, default))
        if extra:
            raise ValueError(f"unknown display joints {sorted(extra)} for {self.name!r}; display joints: {list(self.display_joints)}")
        return {j: cfg[j] for j in self.visual_joint_names if j in cfg}

    def display_vector(self, q: Array, extra: Mapping[str, float] | None = None) -> Array:
        """``display_cfg`` as an array in ``visual_joint_names`` order (for yourdfpy/viser update_cfg)."""
        cfg = self.display_cfg(q, extra)
        return np.array([cfg[j] for j in self.visual_joint_names])

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, n={self.n}, urdf={str(self.urdf_path)!r})"


def _frozen(a: np.ndarray) -> Array:
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out
