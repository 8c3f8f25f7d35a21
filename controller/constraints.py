"""Linear constraints W q_dot <= w: vector field inequalities and joint limits.

A VFI keeps a distance d between two primitives on one side of a safe distance
d_safe (Sec. III-B). With D_dot = J q_dot + zeta (eq. 3), D_tilde the distance
error and zeta_safe = zeta - D_safe_dot:

    restricted zone (stay out, D >= D_safe), eq. (4):
        -J q_dot <= eta_d (D - D_safe) + zeta_safe
    safe zone (stay in, D <= D_safe), eq. (5):
         J q_dot <= eta_d (D_safe - D) - zeta_safe

Squared distances (point, line, segment pairs) use D_safe = d_safe^2 and
D_safe_dot = 2 d_safe d_safe_dot; signed plane distances use d_safe as is.

Each constraint reads robot primitives from per-robot kinematics objects that
have ``tip`` (Point) and ``shaft`` (Segment) attributes; ``robots`` names the
indices of the robots it couples, so a shaft-shaft constraint spans both
robots' columns of the centralized q_dot (eq. 1).
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Literal, NamedTuple, Sequence

import numpy as np

from . import compiled
from . import distances as dist
from .assembly import joint_bounds_into, point_plane_rows
from .dq import Array
from .primitives import segment_from_points

_versions = itertools.count(1)
_generation = [0]


def constraint_generation() -> int:
    """Changes whenever any VFI is created or changed (see ``VFI.version``)."""
    return _generation[0]

Zone = Literal["restricted", "safe"]


class VFIRow(NamedTuple):
    """One measured inequality before assembly: D, J per robot index, zeta, D_safe."""

    D: float
    zeta: float
    D_safe: float
    D_safe_dot: float
    sign: float  # -1 restricted (eq. 4), +1 safe (eq. 5)
    J: dict[int, Array]


class VFIBlock(NamedTuple):
    """A constraint's k rows: D (k,), zeta (k,), and J (k x n_i) for each robot it couples."""

    D: Array
    zeta: Array
    J: tuple[Array, ...]


class ConstraintReport(NamedTuple):
    """What a constraint reports each step, in SI units (m)."""

    id: str
    enabled: bool
    distance: float
    safe_distance: float
    violation: float
    detail: str = ""


class ProgramRows(NamedTuple):
    """A constraint's rows for ``compiled.assemble``: kind, params (k x 8), labels (None:
    the closest feature of each row)."""

    kind: int
    params: Array
    labels: list[str] | None


class VFI:
    """Base class: one or more VFI rows between primitives (eqs. 4 and 5).

    Every change of a public attribute (enabled, d_safe, a primitive, its velocity)
    gives the constraint a new ``version``, so a QP knows when to rebuild its
    compiled program; the primitive arrays are read-only (assign a new array).
    """

    squared: bool = True
    robots: tuple[int, ...] = ()
    version: int = 0
    _last: tuple[list[float], list[str]] = ([], [])
    _source: tuple | None = None  # (holder, first row, rows, labels) of the last compiled step

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, np.ndarray) and not name.startswith("_"):
            value = np.array(value, dtype=float)
            value.flags.writeable = False
        object.__setattr__(self, name, value)
        if not name.startswith("_") and name != "version":
            object.__setattr__(self, "version", next(_versions))
            _generation[0] = self.version

    def program_rows(self) -> ProgramRows | None:
        """The rows for the compiled assembly, or None when this constraint has none
        (the QP then uses the reference assembly)."""
        return None

    @property
    def last_D(self) -> list[float]:
        """D of each row at the last step this constraint took part in."""
        if self._source is None:
            return self._last[0]
        holder, r0, k, _ = self._source
        return holder.D[r0:r0 + k].tolist()

    @property
    def last_detail(self) -> list[str]:
        """Label of each row (closest feature, cuboid wall) at the last step."""
        if self._source is None:
            return self._last[1]
        holder, r0, k, labels = self._source
        if labels is not None:
            return labels
        return [dist.FEATURES[int(x)] for x in holder.feature[r0:r0 + k]]

    def __init__(self, id: str, d_safe: float, zone: Zone, enabled: bool = True):
        if not np.isfinite(d_safe) or d_safe < 0.0:
            raise ValueError(f"constraint {id!r}: d_safe must be finite and >= 0 m, got {d_safe!r}")
        if zone not in ("restricted", "safe"):
            raise ValueError(f"constraint {id!r}: zone must be 'restricted' or 'safe', got {zone!r}")
        self.id = id
        self.d_safe = float(d_safe)
        self.d_safe_dot = 0.0
        self.zone: Zone = zone
        self.enabled = enabled

    @property
    def sign(self) -> float:
        """-1 for a restricted zone (eq. 4), +1 for a safe zone (eq. 5)."""
        return -1.0 if self.zone == "restricted" else 1.0

    def D_safe(self) -> tuple[float, float]:
        """(D_safe, D_safe_dot): d_safe^2 and 2 d_safe d_safe_dot for squared distances."""
        if self.squared:
            return self.d_safe**2, 2.0 * self.d_safe * self.d_safe_dot
        return self.d_safe, self.d_safe_dot

    def measure(self, kins: Sequence[Any]) -> list[tuple[Any, str]]:
        """Subclasses: a list of (Distance or PairDistance, label), one per row."""
        raise NotImplementedError

    def _block(self, kins: Sequence[Any]) -> tuple[VFIBlock, list[str]]:
        """Rows stacked; the default builds them from ``measure``, subclasses may compile it."""
        measured = self.measure(kins)
        D = np.array([m.D for m, _ in measured])
        if len(self.robots) == 2:
            J = (np.array([m.J1 for m, _ in measured]), np.array([m.J2 for m, _ in measured]))
            zeta = np.zeros(len(measured))
        else:
            J = (np.array([m.J for m, _ in measured]),)
            zeta = np.array([m.zeta for m, _ in measured])
        return VFIBlock(D, zeta, J), [label for _, label in measured]

    def block(self, kins: Sequence[Any]) -> VFIBlock:
        """Measure the distances at the current kinematics: D, zeta and J per robot (stacked rows)."""
        b, labels = self._block(kins)
        self._source = None
        self._last = (b.D.tolist(), labels)
        return b

    def rows(self, kins: Sequence[Any]) -> list[VFIRow]:
        """The same measurement as ``block``, one VFIRow per inequality."""
        b = self.block(kins)
        D_safe, D_safe_dot = self.D_safe()
        return [
            VFIRow(float(b.D[k]), float(b.zeta[k]), D_safe, D_safe_dot, self.sign,
                   {r: J[k] for r, J in zip(self.robots, b.J)})
            for k in range(len(b.D))
        ]

    def distance_of(self, D: float) -> float:
        """Distance in m from the measured D (square root of squared distances)."""
        return math.sqrt(max(D, 0.0)) if self.squared else float(D)

    def report(self) -> ConstraintReport:
        """Current distance, safe distance and violation (m) of the worst row."""
        return self.report_of(self.last_D, self.last_detail, self.enabled)

    def measure_report(self, kins: Sequence[Any]) -> ConstraintReport:
        """The report at ``kins`` without changing this constraint's state (any thread)."""
        b, labels = self._block(kins)
        return self.report_of(b.D.tolist(), labels, self.enabled)

    def report_of(self, D_rows: Sequence[float], labels: Sequence[str], enabled: bool) -> ConstraintReport:
        if not D_rows:
            return ConstraintReport(self.id, enabled, float("nan"), self.d_safe, 0.0)
        sign = -self.sign
        worst = None
        for D, label in zip(D_rows, labels):
            d = self.distance_of(D)
            v = sign * (self.d_safe - d)
            if worst is None or v > worst[1]:
                worst = (d, v, label)
        d, v, label = worst
        return ConstraintReport(self.id, enabled, d, self.d_safe, max(v, 0.0), label)


class PointToPlane(VFI):
    """Robot tip against a workspace plane n + eps d_pi: signed d = <t, n> - d_pi.

    Restricted zone: the tip stays on the side the normal points to, at least d_safe away.
    """

    squared = False

    def __init__(self, id: str, robot: int, n: Array, d_pi: float, d_safe: float = 0.0,
                 zone: Zone = "restricted", enabled: bool = True):
        super().__init__(id, d_safe, zone, enabled)
        self.robots = (robot,)
        self.n = np.asarray(n, dtype=float) / np.linalg.norm(n)
        self.d_pi = float(d_pi)
        self.n_dot = np.zeros(3)
        self.d_pi_dot = 0.0

    def measure(self, kins):
        k = kins[self.robots[0]]
        return [(dist.point_to_plane(k.tip, self.n, self.d_pi, self.n_dot, self.d_pi_dot), "")]

    def _block(self, kins):
        tip = kins[self.robots[0]].tip
        D, zeta, J = point_plane_rows(tip.t, tip.J_t, self.n[None], np.array([self.d_pi]),
                                      self.n_dot[None], np.array([self.d_pi_dot]))
        return VFIBlock(D, zeta, (J,)), [""]

    def program_rows(self):
        row = np.concatenate([self.n, [self.d_pi], self.n_dot, [self.d_pi_dot]])
        return ProgramRows(compiled.PLANE, row[None], [""])


class Cuboid(VFI):
    """Tip inside a box: six restricted point-plane rows with inward normals.

    ``center`` (m), ``half_extents`` (m) along the box axes, ``R`` the box axes
    (columns) in the world. Row k keeps <t, n_k> - d_k >= d_safe.
    """

    squared = False
    FACES = ("+x", "-x", "+y", "-y", "+z", "-z")

    def __init__(self, id: str, robot: int, center: Array, half_extents: Array,
                 R: Array | None = None, d_safe: float = 0.0, enabled: bool = True):
        super().__init__(id, d_safe, "restricted", enabled)
        self.robots = (robot,)
        self.center = np.asarray(center, dtype=float)
        self.half_extents = np.asarray(half_extents, dtype=float)
        if np.any(self.half_extents <= 0.0):
            raise ValueError(f"constraint {id!r}: half_extents must be > 0 m, got {half_extents!r}")
        self.R = np.eye(3) if R is None else np.asarray(R, dtype=float)
        # inward normals of the faces +x, -x, +y, -y, +z, -z and their offsets
        axes = self.R.T
        self.normals = np.concatenate([-axes, axes], 0)[[0, 3, 1, 4, 2, 5]]
        wall = self.center[None, :] - self.normals * np.repeat(self.half_extents, 2)[:, None]
        self.offsets = np.einsum("ij,ij->i", wall, self.normals)
        self._zero6x3, self._zero6 = np.zeros((6, 3)), np.zeros(6)

    LABELS = [f"wall {f}" for f in FACES]

    def _block(self, kins):
        tip = kins[self.robots[0]].tip
        D, zeta, J = point_plane_rows(tip.t, tip.J_t, self.normals, self.offsets, self._zero6x3, self._zero6)
        return VFIBlock(D, zeta, (J,)), self.LABELS

    def program_rows(self):
        rows = np.zeros((6, compiled.PARAMS))
        rows[:, 0:3], rows[:, 3] = self.normals, self.offsets
        return ProgramRows(compiled.PLANE, rows, self.LABELS)


class PointToPoint(VFI):
    """Robot tip against a workspace point p: D = ||t - p||^2 (a sphere of radius d_safe)."""

    def __init__(self, id: str, robot: int, p: Array, d_safe: float,
                 zone: Zone = "restricted", enabled: bool = True):
        super().__init__(id, d_safe, zone, enabled)
        self.robots = (robot,)
        self.p = np.asarray(p, dtype=float)
        self.p_dot = np.zeros(3)

    def measure(self, kins):
        return [(dist.point_to_point(kins[self.robots[0]].tip, self.p, self.p_dot), "")]

    def program_rows(self):
        return ProgramRows(compiled.POINT, np.concatenate([self.p, self.p_dot, [0.0, 0.0]])[None], [""])


class LineToPoint(VFI):
    """Robot shaft line against a workspace point p: D = ||p x l - m||^2.

    As a safe zone this is the paper's entry sphere: the shaft stays within
    d_safe (the sphere radius) of the entry point p.
    """

    def __init__(self, id: str, robot: int, p: Array, d_safe: float,
                 zone: Zone = "safe", enabled: bool = True):
        super().__init__(id, d_safe, zone, enabled)
        self.robots = (robot,)
        self.p = np.asarray(p, dtype=float)
        self.p_dot = np.zeros(3)

    def measure(self, kins):
        return [(dist.line_to_point(kins[self.robots[0]].shaft.line, self.p, self.p_dot), "")]

    def program_rows(self):
        return ProgramRows(compiled.LINE_POINT, np.concatenate([self.p, self.p_dot, [0.0, 0.0]])[None], [""])


class TipToTip(VFI):
    """Tips of two robots apart: D = ||t1 - t2||^2, restricted zone (couples both robots)."""

    def __init__(self, id: str, robot1: int, robot2: int, d_safe: float, enabled: bool = True):
        super().__init__(id, d_safe, "restricted", enabled)
        self.robots = (robot1, robot2)

    def measure(self, kins):
        a, b = self.robots
        return [(dist.point_to_point_pair(kins[a].tip, kins[b].tip), "point-point")]

    def program_rows(self):
        return ProgramRows(compiled.TIP_TIP, np.zeros((1, compiled.PARAMS)), ["point-point"])


SEGMENTS = ("shaft", "wrist")
"""A tool's segments for ``ShaftToShaft``: the shaft a -> b, and the wrist b -> tip (the
wrist and jaws beyond the shaft's end, as the straight line from the shaft end to the tip)."""


class ShaftToShaft(VFI):
    """Two tool segments apart: segment-segment squared distance, restricted zone.

    Couples both robots: each row has robot 1's and robot 2's Jacobians side by side.
    ``segments`` names which segment of each robot (``SEGMENTS``; default both shafts);
    d_safe is typically the sum of the radii plus a margin.
    """

    def __init__(self, id: str, robot1: int, robot2: int, d_safe: float, enabled: bool = True,
                 segments: tuple[str, str] = ("shaft", "shaft")):
        super().__init__(id, d_safe, "restricted", enabled)
        self.robots = (robot1, robot2)
        if len(segments) != 2 or any(x not in SEGMENTS for x in segments):
            raise ValueError(f"constraint {id!r}: segments must be two of {list(SEGMENTS)}, got {list(segments)!r}")
        self.segments = tuple(segments)

    def segment(self, kins: Sequence[Any], which: int):
        """Robot ``robots[which]``'s segment (``primitives.Segment``) at the kinematics kins."""
        k = kins[self.robots[which]]
        return k.shaft if self.segments[which] == "shaft" else segment_from_points(k.shaft.b, k.tip)

    def measure(self, kins):
        m = dist.segment_to_segment_pair(self.segment(kins, 0), self.segment(kins, 1))
        return [(m, m.feature)]

    def _block(self, kins):
        D, J1, J2, k = dist.segment_pair_kernel(
            *dist._segment_args(self.segment(kins, 0)), *dist._segment_args(self.segment(kins, 1)),
            compiled.SEGMENT_END_TOLERANCE)
        return VFIBlock(np.array((D,)), np.zeros(1), (J1[None], J2[None])), [dist.FEATURES[k]]

    def program_rows(self):
        row = np.zeros((1, compiled.PARAMS))
        row[0, :2] = [SEGMENTS.index(x) for x in self.segments]
        return ProgramRows(compiled.SHAFT_SHAFT, row, None)


class JointLimits:
    """Joint position and velocity limits of one robot as bounds on q_dot.

    Position limits as velocity dampers (Cheng et al. 1994):
        -k (q - q_min) <= q_dot <= k (q_max - q),  with 0 < k <= 1/dt
    so q never crosses a limit in discrete time, intersected with the velocity
    limits -qd_max <= q_dot <= qd_max. In the form W q_dot <= w this is
    [-I; I] q_dot <= [k (q - q_min); k (q_max - q)] plus the velocity rows;
    the QP passes it to the solver as box bounds.
    """

    def __init__(self, q_min: Array, q_max: Array, qd_max: Array, k: float = 10.0):
        self.q_min = np.asarray(q_min, dtype=float)
        self.q_max = np.asarray(q_max, dtype=float)
        self.qd_max = np.asarray(qd_max, dtype=float)
        if np.any(self.q_min >= self.q_max) or np.any(self.qd_max <= 0.0):
            raise ValueError("joint limits need q_min < q_max and qd_max > 0 for every joint")
        self.k = float(k)

    def bounds(self, q: Array, dt: float) -> tuple[Array, Array]:
        """(lb, ub) on q_dot; when q is outside a limit the bound lets it move back only."""
        lb, ub = np.empty(len(q)), np.empty(len(q))
        self.bounds_into(lb, ub, 0, np.asarray(q, dtype=float), dt)
        return lb, ub

    def bounds_into(self, lb: Array, ub: Array, off: int, q: Array, dt: float) -> None:
        """Write the bounds into lb[off:off+n], ub[off:off+n] (outside a limit by more
        than qd_max/k the joint moves back at full speed, never further out)."""
        joint_bounds_into(lb, ub, off, q, self.q_min, self.q_max, self.qd_max, min(self.k, 1.0 / dt))

    def inequality(self, q: Array, dt: float) -> tuple[Array, Array]:
        """The same limits as rows W q_dot <= w (for inspection and tests)."""
        lb, ub = self.bounds(q, dt)
        n = len(q)
        return np.vstack([-np.eye(n), np.eye(n)]), np.concatenate([-lb, ub])

    def margin(self, q: Array) -> float:
        """Smallest distance of q to its position limits (rad or m; < 0 means outside)."""
        return float(np.min(np.minimum(q - self.q_min, self.q_max - q)))
