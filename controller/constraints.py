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

import math
from typing import Any, Literal, NamedTuple, Sequence

import numpy as np

from . import distances as dist
from ._jit import jit
from .assembly import joint_bounds_into
from .dq import Array
from .layout import LINE_POINT, PARAMS, PLANE, POINT, SEGMENT_END_TOLERANCE, SHAFT, SHAFT_SHAFT, TIP_TIP, WRIST
from .primitives import segment_from_points

Zone = Literal["restricted", "safe"]


class ConstraintReport(NamedTuple):
    """What a constraint reports each step, in SI units (m)."""

    id: str
    enabled: bool
    distance: float
    safe_distance: float
    violation: float
    detail: str = ""


def report(id: str, enabled: bool, d_safe: float, squared: bool, sign: float, D_rows: Sequence[float],
           labels: Sequence[str]) -> ConstraintReport:
    """The report of the worst of a constraint's rows: its distance d (m; sqrt(D) for squared
    distances), d_safe and the violation max(0, -sign (d_safe - d)) (restricted: d below
    d_safe; safe: d above it). No rows (not measured): distance NaN."""
    if len(D_rows) == 0:
        return ConstraintReport(id, enabled, float("nan"), d_safe, 0.0)
    worst = None
    for D, label in zip(D_rows, labels):
        d = math.sqrt(max(D, 0.0)) if squared else float(D)
        v = -sign * (d_safe - d)
        if worst is None or v > worst[1]:
            worst = (d, v, label)
    d, v, label = worst
    return ConstraintReport(id, enabled, d, d_safe, max(v, 0.0), label)


class ProgramRows(NamedTuple):
    """A constraint's rows for the compiled assembly: its kind (``layout``), params (k x
    PARAMS) and a label per row (None: the closest feature of each row, as measured)."""

    kind: int
    params: Array
    labels: tuple[str, ...] | None


class Versioned:
    """Every change of a public attribute gives the object a new ``version`` (a count of
    its own changes), so a QP holding it knows when to rebuild its compiled program.
    Public arrays are stored read-only: change one by assigning a new array."""

    version: int = 0

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, np.ndarray) and not name.startswith("_"):
            value = np.array(value, dtype=float)
            value.flags.writeable = False
        object.__setattr__(self, name, value)
        if not name.startswith("_") and name != "version":
            object.__setattr__(self, "version", self.version + 1)


class VFI(Versioned):
    """Base class: one or more VFI rows between primitives (eqs. 4 and 5).

    Subclasses give ``measure`` (the readable math, one Distance or PairDistance per row)
    and ``program_rows`` (the same rows for the compiled assembly; a test checks both agree).
    """

    squared: bool = True
    robots: tuple[int, ...] = ()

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
        """One (Distance or PairDistance, label) per row at the kinematics kins."""
        raise NotImplementedError

    def program_rows(self) -> ProgramRows:
        """The rows for the compiled assembly."""
        raise NotImplementedError

    def distance_of(self, D: float) -> float:
        """Distance in m from the measured D (square root of squared distances)."""
        return math.sqrt(max(D, 0.0)) if self.squared else float(D)

    def measure_report(self, kins: Sequence[Any]) -> ConstraintReport:
        """The report at ``kins`` (this constraint is not changed; any thread)."""
        measured = self.measure(kins)
        return self.report_of([m.D for m, _ in measured], [label for _, label in measured], self.enabled)

    def report_of(self, D_rows: Sequence[float], labels: Sequence[str], enabled: bool) -> ConstraintReport:
        """The report (``report``) of rows measured as D_rows with these labels."""
        return report(self.id, enabled, self.d_safe, self.squared, self.sign, D_rows, labels)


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

    def program_rows(self):
        row = np.concatenate([self.n, [self.d_pi], self.n_dot, [self.d_pi_dot]])
        return ProgramRows(PLANE, row[None], ("",))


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
        self.set_box(center, half_extents, R)

    def set_box(self, center: Array, half_extents: Array, R: Array | None = None) -> None:
        """Move or resize the box: centre (m), half extents (m, > 0), axes R (columns; None: I).
        The six walls follow (a new ``version``: a QP holding this rebuilds its program)."""
        half = np.asarray(half_extents, dtype=float)
        if np.any(half <= 0.0):
            raise ValueError(f"constraint {self.id!r}: half_extents must be > 0 m, got {half_extents!r}")
        self.center = np.asarray(center, dtype=float)
        self.half_extents = half
        self.R = np.eye(3) if R is None else np.asarray(R, dtype=float)
        # inward normals of the faces +x, -x, +y, -y, +z, -z and their offsets
        axes = self.R.T
        self.normals = np.concatenate([-axes, axes], 0)[[0, 3, 1, 4, 2, 5]]
        wall = self.center[None, :] - self.normals * np.repeat(self.half_extents, 2)[:, None]
        self.offsets = np.einsum("ij,ij->i", wall, self.normals)

    LABELS = tuple(f"wall {f}" for f in FACES)

    def measure(self, kins):
        tip = kins[self.robots[0]].tip
        return [(dist.point_to_plane(tip, n, d), label) for n, d, label in zip(self.normals, self.offsets, self.LABELS)]

    def program_rows(self):
        rows = np.zeros((6, PARAMS))
        rows[:, 0:3], rows[:, 3] = self.normals, self.offsets
        return ProgramRows(PLANE, rows, self.LABELS)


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
        return ProgramRows(POINT, np.concatenate([self.p, self.p_dot, [0.0, 0.0]])[None], ("",))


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
        return ProgramRows(LINE_POINT, np.concatenate([self.p, self.p_dot, [0.0, 0.0]])[None], ("",))


class TipToTip(VFI):
    """Tips of two robots apart: D = ||t1 - t2||^2, restricted zone (couples both robots)."""

    def __init__(self, id: str, robot1: int, robot2: int, d_safe: float, enabled: bool = True):
        super().__init__(id, d_safe, "restricted", enabled)
        self.robots = (robot1, robot2)

    def measure(self, kins):
        a, b = self.robots
        return [(dist.point_to_point_pair(kins[a].tip, kins[b].tip), "point-point")]

    def program_rows(self):
        return ProgramRows(TIP_TIP, np.zeros((1, PARAMS)), ("point-point",))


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
        m = dist.segment_to_segment_pair(self.segment(kins, 0), self.segment(kins, 1), SEGMENT_END_TOLERANCE)
        return [(m, m.feature)]

    def program_rows(self):
        row = np.zeros((1, PARAMS))
        row[0, :2] = [SHAFT if x == "shaft" else WRIST for x in self.segments]
        return ProgramRows(SHAFT_SHAFT, row, None)


class JointLimits(Versioned):
    """Joint position and velocity limits of one robot as bounds on q_dot.

    Position limits as velocity dampers (Cheng et al. 1994):
        -k (q - q_min) <= q_dot <= k (q_max - q),  with 0 < k <= 1/dt
    so q never crosses a limit in discrete time, intersected with the velocity
    limits -qd_max <= q_dot <= qd_max. In the form W q_dot <= w this is
    [-I; I] q_dot <= [k (q - q_min); k (q_max - q)] plus the velocity rows;
    the QP passes it to the solver as box bounds. Like a VFI, every change gives
    it a new ``version``.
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
        joint_bounds_into(lb, ub, 0, np.asarray(q, dtype=float), self.q_min, self.q_max, self.qd_max,
                          self.gain(dt))
        return lb, ub

    def gain(self, dt: float) -> float:
        """The damper gain used at period dt: k, at most 1/dt."""
        return min(self.k, 1.0 / dt)

    def margin(self, q: Array) -> float:
        """Smallest distance of q to its position limits (rad or m; < 0 means outside)."""
        return limit_margin(np.asarray(q, dtype=float), self.q_min, self.q_max)


@jit
def limit_margin(q: Array, q_min: Array, q_max: Array) -> float:
    """min_j min(q_j - q_min_j, q_max_j - q_j) (compiled: the period rows read it every period)."""
    m = np.inf
    for j in range(q.shape[0]):
        m = min(m, q[j] - q_min[j], q_max[j] - q[j])
    return m
