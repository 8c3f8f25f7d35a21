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

A constraint geometry is declared once, in this module: a compiled row kernel that gives
each row's D, its Jacobian row J and zeta from the robots' kinematics blocks (``layout``),
and a VFI subclass naming that kernel (``kernel``), its one name (``kind``, as scenes and
reports spell it), its robots, its params and its row labels. The base class ``VFI``
derives the rest from them: the rows of the compiled step (``program_rows``), the
measurement (``measure``: the compiled kernel, the code the real-time step runs), the
inequalities (``inequalities``) and the report (``measure_report``).
``GEOMETRIES`` lists the geometries; the row kinds are derived from it (``KERNELS``: each
kernel once, a row's kind its index), and ``measure_row`` dispatches a row to its kernel. The
readable Python version of every geometry's rows is the test oracle's
(``tests/controller/reference_rows.py``).

``robots`` names the indices of the robots a constraint couples, so a shaft-shaft
constraint spans both robots' columns of the centralized q_dot (eq. 1).
"""

from __future__ import annotations

import math
from typing import Any, Callable, ClassVar, Literal, NamedTuple, Sequence

import numpy as np

from . import program
from ._jit import jit
from .assembly import joint_bounds_into, vfi_inequalities_into
from .distances import (
    FEATURES,
    LINE_POINT,
    POINT_POINT,
    dot,
    point_line_gradient,
    point_point_gradient,
    segment_pair_kernel,
)
from .dq import Array
from .layout import (
    J_L,
    J_M,
    J_T,
    KIND_A,
    KIND_B,
    KIND_GEOMETRY,
    PARAMS,
    ROBOT_COL,
    ROW_PARAMS,
    SEGMENT_END_TOLERANCE,
    SHAFT,
    SHAFT_L,
    SHAFT_M,
    TIP_T,
    WRIST,
    block_dofs,
    pack,
    robot_table,
)
from .rows import add_chained, robot_block, segment_of

Zone = Literal["restricted", "safe"]
"""A VFI's zone: restricted (stay out, D >= D_safe, eq. 4) or safe (stay in, D <= D_safe, eq. 5)."""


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
    """The report of the worst of a constraint's rows.

    Its distance d (m; sqrt(D) for squared distances), d_safe and the violation
    max(0, -sign (d_safe - d)) (restricted: d below d_safe; safe: d above it). No rows (not
    measured): distance NaN.
    """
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
    """A constraint's rows for the compiled assembly.

    Its row kind (the index of its kernel in ``KERNELS``), params (k x PARAMS) and a label per row
    (None: the closest feature of each row, as measured).
    """

    kind: int
    params: Array
    labels: tuple[str, ...] | None


class Measured(NamedTuple):
    """A constraint's k rows as the compiled step measures them.

    D (k,) in m or m^2, J (k, N) over every robot's columns of q_dot, zeta (k,)
    (D_dot = J q_dot + zeta), a label per row.
    """

    D: Array
    J: Array
    zeta: Array
    labels: tuple[str, ...]


class Inequalities(NamedTuple):
    """Rows W q_dot <= w of Problem (6): W (k, N), w (k,)."""

    W: Array
    w: Array


class Versioned:
    """An object whose every change gives it a new ``version``.

    Each change of a public attribute counts (``version``: its own changes), so a QP holding it
    knows when to rebuild its compiled program. Public arrays are stored read-only: change one by
    assigning a new array.
    """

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

    A subclass (a geometry, one of ``GEOMETRIES``) names its compiled row kernel (``kernel``)
    and itself (``kind``), and gives ``params`` (one row of PARAMS numbers per VFI row, read
    by its kernel) and ``labels``; this class derives the program rows, the measurement, the
    inequalities and the report from them, so each geometry's math is written once, in its
    kernel.
    """

    kernel: ClassVar[Callable[..., tuple[float, float, int]] | None] = None  # a geometry names its own
    kind: ClassVar[str] = ""  # a geometry's one name, as scenes spell it (``app.sim.kinds``)
    labels: ClassVar[tuple[str, ...] | None] = ("",)  # per row; None: each row's closest feature
    squared: bool = True
    robots: tuple[int, ...] = ()

    def __init__(self, id: str, d_safe: float, zone: Zone, enabled: bool = True):
        if type(self).kernel not in KERNELS:
            raise TypeError(f"constraint {id!r}: {type(self).__name__} names no row kernel (kernel "
                            f"{type(self).kernel!r}); a geometry is one of {', '.join(GEOMETRY_NAMES)}")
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

    def params(self) -> Array:
        """(k, PARAMS): the numbers each of the k rows' kernel reads (its workspace primitive)."""
        raise NotImplementedError

    def program_rows(self) -> ProgramRows:
        """The rows for the compiled assembly; a row's kind is its kernel's index in ``KERNELS``."""
        return ProgramRows(KERNELS.index(type(self).kernel), np.asarray(self.params(), dtype=float), self.labels)

    def measure(self, kins: Sequence[Any]) -> Measured:
        """The rows at ``kins``, measured by the compiled kernel the step runs (any thread).

        ``kins``: per robot, a flat ``block``, or ``tip``, ``rotation`` and ``shaft``.
        """
        blocks = [pack(k) for k in kins]
        robots = robot_table([block_dofs(b) for b in blocks])
        kinds, values, span = program.constraint_rows(self, 0, len(kins))
        k, N = len(kinds), int(robots[-1, ROBOT_COL] + block_dofs(blocks[-1]))
        J, D, zeta, feature = np.empty((k, N)), np.empty(k), np.empty(k), np.empty(k)
        measure_rows(J, D, zeta, feature, np.concatenate(blocks), robots, kinds, values)
        labels = span.labels if span.labels is not None else tuple(FEATURES[int(f)] for f in feature)
        return Measured(D, J, zeta, labels)

    def inequalities(self, kins: Sequence[Any], eta_d: float) -> Inequalities:
        """This constraint's rows of Problem (6) at ``kins``, as the compiled step writes them.

        With D, J, zeta of ``measure``, (D_safe, D_safe_dot) of ``D_safe`` and sign -1
        (restricted zone) or +1 (safe zone), each row is

            sign J q_dot <= -sign [eta_d (D - D_safe) + zeta - D_safe_dot]

        (eq. 4 for sign -1, eq. 5 for +1), scaled so the row of W has unit norm, without the
        step's discretization feedback (``qp``).

        Args:
            kins: per robot of the problem, its kinematics (as for ``measure``).
            eta_d: the VFI gain (1/s).

        Returns:
            Inequalities(W, w): W (k, N) over every robot's columns, w (k,).
        """
        m = self.measure(kins)
        k, N = m.J.shape
        W, w, norms = np.empty((k, N)), np.empty(k), np.empty(k)
        D_safe, D_safe_dot = self.D_safe()
        vfi_inequalities_into(W, w, norms, m.J, m.D, m.zeta, np.full(k, D_safe), np.full(k, D_safe_dot),
                              np.full(k, self.sign), np.full(k, np.nan), np.zeros(k), np.full(k, np.nan), float(eta_d),
                              1.0)
        return Inequalities(W, w)

    def distance_of(self, D: float) -> float:
        """Distance in m from the measured D (square root of squared distances)."""
        return math.sqrt(max(D, 0.0)) if self.squared else float(D)

    def measure_report(self, kins: Sequence[Any]) -> ConstraintReport:
        """The report at ``kins`` (this constraint is not changed; any thread)."""
        m = self.measure(kins)
        return self.report_of(m.D.tolist(), m.labels, self.enabled)

    def report_of(self, D_rows: Sequence[float], labels: Sequence[str], enabled: bool) -> ConstraintReport:
        """The report (``report``) of rows measured as D_rows with these labels."""
        return report(self.id, enabled, self.d_safe, self.squared, self.sign, D_rows, labels)


# ---------------------------------------------------------------------------- the geometries
# Each geometry: its compiled kernel and its class. A kernel writes its row's Jacobian into
# Jrow (zeroed, N wide) at robot a's columns ca (and robot b's, cb: the same robot for
# one-robot rows) and returns (D, zeta, feature): feature is a ``distances.FEATURES`` code for
# rows labelled by their closest feature, else NO_FEATURE. P is the row's PARAMS params;
# Va, Ja (Vb, Jb) the values and Jacobian rows of the robots' blocks.

NO_FEATURE = 0
"""The feature of a row labelled by its geometry's ``labels``, not by its closest feature."""


@jit
def plane_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb):
    """The row of the tip against a plane: signed d = <t, n> - d_pi.

    P = (n, d_pi, n_dot, d_pi_dot): J = n^T J_t, zeta = <t, n_dot> - d_pi_dot.
    """
    t = Va[TIP_T:TIP_T + 3]
    add_chained(Jrow, ca, P[0:3], Ja[J_T:J_T + 3])
    d = P[0] * t[0] + P[1] * t[1] + P[2] * t[2] - P[3]
    zeta = P[4] * t[0] + P[5] * t[1] + P[6] * t[2] - P[7]
    return d, zeta, NO_FEATURE


class PointToPlane(VFI):
    """Robot tip against a workspace plane n + eps d_pi: signed d = <t, n> - d_pi.

    Restricted zone: the tip stays on the side the normal points to, at least d_safe away.
    Params: n (3), d_pi, n_dot (3), d_pi_dot.
    """

    kernel = plane_row
    kind = "tip-plane"
    squared = False

    def __init__(self, id: str, robot: int, n: Array, d_pi: float, d_safe: float = 0.0,
                 zone: Zone = "restricted", enabled: bool = True):
        super().__init__(id, d_safe, zone, enabled)
        self.robots = (robot,)
        self.n = np.asarray(n, dtype=float) / np.linalg.norm(n)
        self.d_pi = float(d_pi)
        self.n_dot = np.zeros(3)
        self.d_pi_dot = 0.0

    def params(self):
        return np.concatenate([self.n, [self.d_pi], self.n_dot, [self.d_pi_dot]])[None]


class Cuboid(VFI):
    """Tip inside a box: six restricted point-plane rows (``plane_row``) with inward normals.

    ``center`` (m), ``half_extents`` (m) along the box axes, ``R`` the box axes
    (columns) in the world. Row k keeps <t, n_k> - d_k >= d_safe.
    """

    kernel = plane_row
    kind = "workspace-cuboid"
    squared = False
    FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
    labels = tuple(f"wall {f}" for f in FACES)

    def __init__(self, id: str, robot: int, center: Array, half_extents: Array,
                 R: Array | None = None, d_safe: float = 0.0, enabled: bool = True):
        super().__init__(id, d_safe, "restricted", enabled)
        self.robots = (robot,)
        self.set_box(center, half_extents, R)

    def set_box(self, center: Array, half_extents: Array, R: Array | None = None) -> None:
        """Move or resize the box; the six walls follow.

        Centre (m), half extents (m, > 0), axes R (columns; None: I). A new ``version``: a QP holding
        this rebuilds its program.
        """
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

    def params(self):
        rows = np.zeros((6, PARAMS))
        rows[:, 0:3], rows[:, 3] = self.normals, self.offsets
        return rows


@jit
def point_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb):
    """The row of the tip against a point: D = ||t - p||^2.

    p = P[0:3] moving at p_dot = P[3:6]: J = dD/dt^T J_t, zeta = <dD/dp, p_dot>.
    """
    D, g_t, g_p = point_point_gradient(Va[TIP_T:TIP_T + 3], P[0:3])
    add_chained(Jrow, ca, g_t, Ja[J_T:J_T + 3])
    return D, dot(g_p, P[3:6]), NO_FEATURE


class PointToPoint(VFI):
    """Robot tip against a workspace point p: D = ||t - p||^2 (a sphere of radius d_safe).

    Params: p (3), p_dot (3).
    """

    kernel = point_row
    kind = "tip-sphere"

    def __init__(self, id: str, robot: int, p: Array, d_safe: float,
                 zone: Zone = "restricted", enabled: bool = True):
        super().__init__(id, d_safe, zone, enabled)
        self.robots = (robot,)
        self.p = np.asarray(p, dtype=float)
        self.p_dot = np.zeros(3)

    def params(self):
        return np.concatenate([self.p, self.p_dot, [0.0, 0.0]])[None]


@jit
def line_point_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb):
    """The row of the shaft line against a point: D = ||p x l - m||^2.

    The shaft line l + eps m, the point p = P[0:3] moving at P[3:6]:
    J = dD/dl^T J_l + dD/dm^T J_m, zeta = <dD/dp, p_dot>.
    """
    D, g_p, g_l, g_m = point_line_gradient(P[0:3], Va[SHAFT_L:SHAFT_L + 3], Va[SHAFT_M:SHAFT_M + 3])
    add_chained(Jrow, ca, g_l, Ja[J_L:J_L + 3])
    add_chained(Jrow, ca, g_m, Ja[J_M:J_M + 3])
    return D, dot(g_p, P[3:6]), NO_FEATURE


class LineToPoint(VFI):
    """Robot shaft line against a workspace point p: D = ||p x l - m||^2. Params: p, p_dot.

    As a safe zone this is the paper's entry sphere: the shaft stays within
    d_safe (the sphere radius) of the entry point p.
    """

    kernel = line_point_row
    kind = "entry-sphere"

    def __init__(self, id: str, robot: int, p: Array, d_safe: float,
                 zone: Zone = "safe", enabled: bool = True):
        super().__init__(id, d_safe, zone, enabled)
        self.robots = (robot,)
        self.p = np.asarray(p, dtype=float)
        self.p_dot = np.zeros(3)

    def params(self):
        return np.concatenate([self.p, self.p_dot, [0.0, 0.0]])[None]


@jit
def tip_tip_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb):
    """D = ||t_a - t_b||^2 of the tips of robots a and b: each robot's part chained with its J_t."""
    D, g1, g2 = point_point_gradient(Va[TIP_T:TIP_T + 3], Vb[TIP_T:TIP_T + 3])
    add_chained(Jrow, ca, g1, Ja[J_T:J_T + 3])
    add_chained(Jrow, cb, g2, Jb[J_T:J_T + 3])
    return D, 0.0, NO_FEATURE


class TipToTip(VFI):
    """Tips of two robots apart: D = ||t1 - t2||^2, restricted zone (couples both robots)."""

    kernel = tip_tip_row
    kind = "tip-tip"
    labels = ("point-point",)

    def __init__(self, id: str, robot1: int, robot2: int, d_safe: float, enabled: bool = True):
        super().__init__(id, d_safe, "restricted", enabled)
        self.robots = (robot1, robot2)

    def params(self):
        return np.zeros((1, PARAMS))


SEGMENTS = ("shaft", "wrist")
"""A tool's segments (``ShaftToShaft``, ``ShaftToPoint``): the shaft a -> b, and the wrist b -> tip
(the wrist and jaws beyond the shaft's end, as the straight line from the shaft end to the tip)."""


def segment_code(id: str, segment: str) -> float:
    """``layout.SHAFT`` or ``WRIST`` for a name of ``SEGMENTS``; ValueError for another name."""
    if segment not in SEGMENTS:
        raise ValueError(f"constraint {id!r}: a segment is one of {list(SEGMENTS)}, got {segment!r}")
    return float(SHAFT if segment == "shaft" else WRIST)


@jit
def segment_pair_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb):
    """The row of two robots' segments: their squared distance, closest-feature form.

    Robot a's segment P[0] and robot b's segment P[1] (SHAFT or WRIST), by
    ``distances.segment_pair_kernel``; zeta 0.
    """
    a1, Ja1, b1, Jb1, l1, m1, Jl1, Jm1 = segment_of(Va, Ja, P[0])
    a2, Ja2, b2, Jb2, l2, m2, Jl2, Jm2 = segment_of(Vb, Jb, P[1])
    D, J1, J2, feature = segment_pair_kernel(a1, Ja1, b1, Jb1, l1, m1, Jl1, Jm1,
                                             a2, Ja2, b2, Jb2, l2, m2, Jl2, Jm2, SEGMENT_END_TOLERANCE)
    for j in range(J1.shape[0]):
        Jrow[ca + j] += J1[j]
    for j in range(J2.shape[0]):
        Jrow[cb + j] += J2[j]
    return D, 0.0, feature


class ShaftToShaft(VFI):
    """Two tool segments apart: segment-segment squared distance, restricted zone.

    Couples both robots: each row has robot 1's and robot 2's Jacobians side by side.
    ``segments`` names which segment of each robot (``SEGMENTS``; default both shafts);
    d_safe is typically the sum of the radii plus a margin. Each row is labelled by its
    closest feature. Params: the two segments (SHAFT or WRIST).
    """

    kernel = segment_pair_row
    kind = "shaft-shaft"
    labels = None

    def __init__(self, id: str, robot1: int, robot2: int, d_safe: float, enabled: bool = True,
                 segments: tuple[str, str] = ("shaft", "shaft")):
        super().__init__(id, d_safe, "restricted", enabled)
        self.robots = (robot1, robot2)
        if len(segments) != 2 or any(x not in SEGMENTS for x in segments):
            raise ValueError(f"constraint {id!r}: segments must be two of {list(SEGMENTS)}, got {list(segments)!r}")
        self.segments = tuple(segments)

    def params(self):
        row = np.zeros((1, PARAMS))
        row[0, :2] = [segment_code(self.id, x) for x in self.segments]
        return row


@jit
def segment_point_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb):
    """The row of a robot's segment against a point: squared distance, closest-feature form.

    Robot a's segment P[0] (SHAFT or WRIST, a -> b), the point p = P[1:4] moving at
    p_dot = P[4:7]. With s the parameter of p's projection on the segment: inside (0, 1) the
    line-point distance D = ||p x l - m||^2 (J = dD/dl^T J_l + dD/dm^T J_m, feature
    LINE_POINT), at an end e (a or b) the point-point D = ||e - p||^2 (J = dD/de^T J_e,
    POINT_POINT); zeta = <dD/dp, p_dot>.
    """
    a, J_a, b, J_b, l, m, J_l, J_m = segment_of(Va, Ja, P[0])
    p = P[1:4]
    d = b - a
    L2 = dot(d, d)
    s = dot(p - a, d) / L2 if L2 > 0.0 else 0.0
    if SEGMENT_END_TOLERANCE < s < 1.0 - SEGMENT_END_TOLERANCE:
        D, g_p, g_l, g_m = point_line_gradient(p, l, m)
        add_chained(Jrow, ca, g_l, J_l)
        add_chained(Jrow, ca, g_m, J_m)
        return D, dot(g_p, P[4:7]), LINE_POINT
    if s < 0.5:
        D, g_e, g_p = point_point_gradient(a, p)
        add_chained(Jrow, ca, g_e, J_a)
    else:
        D, g_e, g_p = point_point_gradient(b, p)
        add_chained(Jrow, ca, g_e, J_b)
    return D, dot(g_p, P[4:7]), POINT_POINT


class ShaftToPoint(VFI):
    """A tool segment kept away from a workspace point p: squared segment-point distance.

    p is, say, an artery or a nerve modelled as a point; restricted zone by default (a safe zone
    keeps the segment within d_safe of p). Unlike the shaft's line (``LineToPoint``), the segment
    ends: a point beyond the tool tip or behind the shaft's start is measured from that end.
    ``segment``: ``SEGMENTS``. Each row is labelled by its closest feature. Params: the segment
    (SHAFT or WRIST), p (3), p_dot (3).
    """

    kernel = segment_point_row
    kind = "shaft-point"
    labels = None

    def __init__(self, id: str, robot: int, p: Array, d_safe: float, zone: Zone = "restricted",
                 enabled: bool = True, segment: str = "shaft"):
        super().__init__(id, d_safe, zone, enabled)
        self.robots = (robot,)
        segment_code(id, segment)
        self.segment = segment
        self.p = np.asarray(p, dtype=float)
        self.p_dot = np.zeros(3)

    def params(self):
        return np.concatenate([[segment_code(self.id, self.segment)], self.p, self.p_dot, [0.0]])[None]


# ---------------------------------------------------------------------------- the dispatch

GEOMETRIES = (PointToPlane, Cuboid, PointToPoint, LineToPoint, TipToTip, ShaftToShaft, ShaftToPoint)
"""Every geometry; a VFI whose kernel is none of theirs cannot be made (``VFI.__init__``)."""
GEOMETRY_NAMES = tuple(g.__name__ for g in GEOMETRIES)
KERNELS = tuple(dict.fromkeys(g.kernel for g in GEOMETRIES))
"""Every row kernel once, in the order of ``GEOMETRIES``: a row's kind is its kernel's index."""
PLANE_ROW, POINT_ROW, LINE_POINT_ROW, TIP_TIP_ROW, SEGMENT_PAIR_ROW, SEGMENT_POINT_ROW = (
    KERNELS.index(k) for k in (plane_row, point_row, line_point_row, tip_tip_row, segment_pair_row, segment_point_row))
"""The row kind of each kernel (named as the kernel), for ``measure_row``'s dispatch."""


@jit
def measure_row(Jrow, blocks, robots, kind, P):
    """Measure one row by the kernel of its kind: return (D, zeta, feature).

    Writes the row's Jacobian into Jrow (zeroed, N wide); ``kind`` is the row's entry of the
    row-kinds table, P its PARAMS params.
    """
    k, a, b = kind[KIND_GEOMETRY], kind[KIND_A], kind[KIND_B]
    Va, Ja = robot_block(blocks, robots, a)
    Vb, Jb = robot_block(blocks, robots, b)
    ca, cb = robots[a, ROBOT_COL], robots[b, ROBOT_COL]
    if k == PLANE_ROW:
        return plane_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb)
    if k == POINT_ROW:
        return point_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb)
    if k == LINE_POINT_ROW:
        return line_point_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb)
    if k == TIP_TIP_ROW:
        return tip_tip_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb)
    if k == SEGMENT_PAIR_ROW:
        return segment_pair_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb)
    if k == SEGMENT_POINT_ROW:
        return segment_point_row(Jrow, P, Va, Ja, ca, Vb, Jb, cb)
    return np.nan, np.nan, NO_FEATURE  # no kernel (a program no VFI built): non-finite, the robots hold still


@jit
def measure_rows(J, D, zeta, feature, blocks, robots, kinds, rows):
    """Every row of the program: J (m x N) zeroed and filled, D, zeta, feature (m,)."""
    for r in range(kinds.shape[0]):
        for j in range(J.shape[1]):
            J[r, j] = 0.0
        D[r], zeta[r], f = measure_row(J[r], blocks, robots, kinds[r], rows[r, ROW_PARAMS:ROW_PARAMS + PARAMS])
        feature[r] = f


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

    kind: ClassVar[str] = "joint-limits"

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
