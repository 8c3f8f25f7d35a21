"""The readable distances between primitives (DQ Robotics' ``DQ_Kinematics.*`` names): the
test oracle of the row kernels of ``controller.constraints``.

Each chains the compiled gradients of ``controller.distances`` with a ``primitives`` object's
Jacobians in numpy, one function per pair of primitives, so D_dot = J q_dot + zeta (eq. 3).
Point, line and line-line distances are squared (m^2); point-plane distances are signed (m).
``test_dqrobotics_oracle`` checks them against DQ Robotics, ``test_distances`` against finite
differences.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from controller.distances import (
    FEATURES,
    line_line_gradient,
    point_line_gradient,
    point_point_gradient,
    segment_pair_kernel,
)
from controller.dq import Array
from controller.primitives import Line, Plane, Point, Segment

_ZERO3 = np.zeros(3)


class Distance(NamedTuple):
    """D (m^2 or m), its Jacobian J (n,) and residual zeta: D_dot = J q_dot + zeta."""

    D: float
    J: Array
    zeta: float


class PairDistance(NamedTuple):
    """A distance between primitives on two robots: D_dot = J1 q1_dot + J2 q2_dot.

    ``feature`` names the closest features for segment pairs
    ("line-line", "point-line", "line-point", "point-point").
    """

    D: float
    J1: Array
    J2: Array
    feature: str = ""


def _line_chain(line: Line, g_l: Array, g_m: Array) -> Array:
    return g_l @ line.J_l + g_m @ line.J_m


# --- robot primitive against workspace primitive (DQ Robotics names) ---


def point_to_point(point: Point, p: Array, p_dot: Array = _ZERO3) -> Distance:
    """D = ||t - p||^2; J = 2 vec3(t - p)^T J_t; zeta = 2 <t - p, -p_dot>."""
    D, g_t, g_p = point_point_gradient(point.t, p)
    return Distance(D, g_t @ point.J_t, float(g_p @ p_dot))


def point_to_line(
    point: Point, l: Array, m: Array, l_dot: Array = _ZERO3, m_dot: Array = _ZERO3
) -> Distance:
    """Robot point t, workspace line l + eps m: D = ||t x l - m||^2.

    J = 2 vec3(t x l - m)^T S(l)^T J_t;  zeta = 2 <t x l_dot - m_dot, t x l - m>.
    """
    D, g_t, g_l, g_m = point_line_gradient(point.t, l, m)
    return Distance(D, g_t @ point.J_t, float(g_l @ l_dot + g_m @ m_dot))


def line_to_point(line: Line, p: Array, p_dot: Array = _ZERO3) -> Distance:
    """Robot line l + eps m, workspace point p (the entry sphere): D = ||p x l - m||^2.

    J = 2 vec3(p x l - m)^T (S(p) J_l - J_m);  zeta = 2 <p_dot x l, p x l - m>.
    """
    D, g_p, g_l, g_m = point_line_gradient(p, line.l, line.m)
    return Distance(D, _line_chain(line, g_l, g_m), float(g_p @ p_dot))


def line_to_line(
    line: Line, l2: Array, m2: Array, l2_dot: Array = _ZERO3, m2_dot: Array = _ZERO3
) -> Distance:
    """Robot line against a workspace line: squared distance of ``line_line_gradient``."""
    D, g_l1, g_m1, g_l2, g_m2, _ = line_line_gradient(line.l, line.m, l2, m2)
    return Distance(D, _line_chain(line, g_l1, g_m1), float(g_l2 @ l2_dot + g_m2 @ m2_dot))


def point_to_plane(
    point: Point, n: Array, d_pi: float, n_dot: Array = _ZERO3, d_pi_dot: float = 0.0
) -> Distance:
    """Signed distance d = <t, n> - d_pi from a robot point to a workspace plane.

    J = vec3(n)^T J_t;  zeta = <t, n_dot> - d_pi_dot.
    """
    return Distance(
        float(point.t @ n - d_pi), n @ point.J_t, float(point.t @ n_dot - d_pi_dot)
    )


def plane_to_point(plane: Plane, p: Array, p_dot: Array = _ZERO3) -> Distance:
    """Signed distance d = <p, n> - d_pi from a robot plane to a workspace point p.

    J = vec3(p)^T J_n - J_dpi;  zeta = <p_dot, n>.
    """
    return Distance(
        float(p @ plane.n - plane.d_pi), p @ plane.J_n - plane.J_dpi, float(p_dot @ plane.n)
    )


# --- primitives on two robots ---


def point_to_point_pair(p1: Point, p2: Point) -> PairDistance:
    """D = ||t1 - t2||^2 between points on robots 1 and 2."""
    D, g1, g2 = point_point_gradient(p1.t, p2.t)
    return PairDistance(D, g1 @ p1.J_t, g2 @ p2.J_t, "point-point")


def point_to_line_pair(point: Point, line: Line) -> PairDistance:
    """D = ||t x l - m||^2, point on robot 1 and line on robot 2."""
    D, g_t, g_l, g_m = point_line_gradient(point.t, line.l, line.m)
    return PairDistance(D, g_t @ point.J_t, _line_chain(line, g_l, g_m), "point-line")


def line_to_line_pair(line1: Line, line2: Line) -> PairDistance:
    """Squared line-line distance, line on robot 1 and line on robot 2."""
    D, g_l1, g_m1, g_l2, g_m2, _ = line_line_gradient(line1.l, line1.m, line2.l, line2.m)
    return PairDistance(
        D, _line_chain(line1, g_l1, g_m1), _line_chain(line2, g_l2, g_m2), "line-line"
    )


def _segment_args(seg: Segment) -> tuple:
    c = np.ascontiguousarray
    return (seg.a.t, c(seg.a.J_t), seg.b.t, c(seg.b.J_t), seg.line.l, seg.line.m, c(seg.line.J_l), c(seg.line.J_m))


def segment_to_segment_pair(
    seg1: Segment, seg2: Segment, end_tolerance: float = 1e-9
) -> PairDistance:
    """Squared distance between two shaft segments on two robots, closest-feature form.

    The closest points are found on the finite segments; then the matching
    infinite-primitive form gives D and its Jacobians: both interior ->
    line-line; an end of one and the interior of the other -> point-line;
    two ends -> point-point. Two coplanar shafts that do not touch therefore
    have a positive distance, where the infinite lines would give 0.
    """
    D, J1, J2, k = segment_pair_kernel(*_segment_args(seg1), *_segment_args(seg2), end_tolerance)
    return PairDistance(D, J1, J2, FEATURES[k])
