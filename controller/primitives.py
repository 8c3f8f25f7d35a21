"""Primitive kinematics from a frame's pose and its geometric Jacobian.

Input everywhere is what pinocchio gives for a frame with
``ReferenceFrame.LOCAL_WORLD_ALIGNED``: the frame origin t (m, world), its
rotation (matrix R or quaternion r) and the 6 x n Jacobian J6 whose rows 0:3 map
q_dot to the origin's linear velocity (m/s, world) and rows 3:6 to the angular
velocity w (rad/s, world).

Output are the primitives of Sec. III-B with their Jacobians, all in vec3 form.
DQ Robotics writes the same Jacobians with 4 or 8 rows; ours drop the rows that
are identically zero (the real parts of pure quaternions):

* translation Jacobian J_t (3 x n): t_dot = J_t q_dot; DQ's ``translation_jacobian``
  rows 1:4;
* rotation Jacobian J_r (4 x n): vec4 r_dot = J_r q_dot, from r_dot = (1/2) w r;
* line Jacobian (J_l, J_m) (3 x n each): l_dot = J_l q_dot, m_dot = J_m q_dot, for a
  line l + eps m along a frame axis; DQ's ``line_jacobian`` rows 1:4 and 5:8;
* plane Jacobian (J_n 3 x n, J_dpi 1 x n) for a plane normal to a frame axis.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .dq import Array, cross, crossmatrix, haminus4


class Point(NamedTuple):
    """A point t (m) attached to a robot and its translation Jacobian J_t (3 x n)."""

    t: Array
    J_t: Array


class Rotation(NamedTuple):
    """A rotation r (unit quaternion, vec4) and its rotation Jacobian J_r (4 x n)."""

    r: Array
    J_r: Array


class Line(NamedTuple):
    """A Pluecker line l + eps m with Jacobians: l_dot = J_l q_dot, m_dot = J_m q_dot."""

    l: Array
    m: Array
    J_l: Array
    J_m: Array


class Plane(NamedTuple):
    """A plane n + eps d_pi (d_pi = <p, n>, m) with Jacobians J_n (3 x n) and J_dpi (n,)."""

    n: Array
    d_pi: float
    J_n: Array
    J_dpi: Array


class Segment(NamedTuple):
    """A line segment (a tool shaft) from end ``a`` to end ``b`` on one rigid link.

    ``line`` is the Pluecker line through both ends, directed from a to b.
    """

    line: Line
    a: Point
    b: Point


def translation_jacobian(J6: Array) -> Array:
    """J_t = rows 0:3 of the LOCAL_WORLD_ALIGNED Jacobian (origin velocity, world)."""
    return J6[:3]


def point_jacobian(t_frame: Array, J6: Array, p: Array) -> Array:
    """J_t of a world point p rigidly attached to the frame: v_p = v + w x (p - t).

    v_p = J_v q_dot - S(p - t) J_w q_dot.
    """
    return J6[:3] - crossmatrix(p - t_frame) @ J6[3:]


def rotation_jacobian(r: Array, J6: Array) -> Array:
    """J_r with vec4 r_dot = J_r q_dot.

    r_dot = (1/2) w r with w the world angular velocity, so
    vec4 r_dot = (1/2) H-4(r) [0; J_w] q_dot.
    """
    return 0.5 * haminus4(r)[:, 1:] @ J6[3:]


def line_from_frame(t: Array, R: Array, J6: Array, axis: Array) -> Line:
    """Line through the frame origin t along the frame axis (unit, frame coordinates).

    l = R axis;  m = t x l;
    l_dot = w x l = -S(l) J_w q_dot;
    m_dot = t_dot x l + t x l_dot = (-S(l) J_v - S(t) S(l) J_w) q_dot.
    """
    l = R @ axis
    Sl = crossmatrix(l)
    J_l = -Sl @ J6[3:]
    J_m = -Sl @ J6[:3] + crossmatrix(t) @ J_l
    return Line(l, cross(t, l), J_l, J_m)


def plane_from_frame(t: Array, R: Array, J6: Array, axis: Array) -> Plane:
    """Plane through the frame origin t with normal along the frame axis.

    n = R axis;  d_pi = <t, n>;
    n_dot = -S(n) J_w q_dot;  d_pi_dot = <t_dot, n> + <t, n_dot>.
    """
    n = R @ axis
    J_n = -crossmatrix(n) @ J6[3:]
    J_dpi = n @ J6[:3] + t @ J_n
    return Plane(n, float(t @ n), J_n, J_dpi)


def segment_from_points(a: Point, b: Point) -> Segment:
    """Segment a -> b on one rigid link, with the Pluecker line through both ends.

    l = (b - a)/L, m = a x l; l_dot = (I - l l^T)(b_dot - a_dot)/L, m_dot = a_dot x l + a x l_dot.
    """
    d = b.t - a.t
    L = float(np.linalg.norm(d))
    if L <= 0.0:
        raise ValueError("segment end points coincide: a segment needs two distinct ends")
    l = d / L
    J_l = (np.eye(3) - np.outer(l, l)) @ (b.J_t - a.J_t) / L
    J_m = -crossmatrix(l) @ a.J_t + crossmatrix(a.t) @ J_l
    return Segment(Line(l, cross(a.t, l), J_l, J_m), a, b)
