"""Cross-check of controller.primitives / controller.distances against DQ Robotics.

DQ Robotics' inputs are built from our primitives: the 8 x n pose Jacobian
J_x (vec8 x_dot = J_x q_dot) follows from x = r + eps (1/2) t r as

    J_x = [ J_r ; (1/2) (H-4(r) [0; J_t] + H+4(t) J_r) ],

and DQ Robotics derives its own translation, rotation, line and plane Jacobians
from it. Conventions found (and asserted below):

* DQ translation_jacobian is 4 x n with a zero first row; rows 1:4 are our J_t.
* DQ rotation_jacobian is our J_r (4 x n) exactly.
* DQ line_jacobian is 8 x n [0; J_l; 0; J_m]; plane_jacobian is 8 x n
  [0; J_n; J_dpi; 0 0 0] (the plane n + eps d has d in the real part of the dual).
* Distances, distance Jacobians and residuals agree with ours with the same sign
  and scale: squared for point/line pairs, signed and not squared for planes
  (despite the word "squared" in DQ Robotics' docstrings for the plane functions).
"""

from __future__ import annotations

import numpy as np
import pytest
from dqrobotics import DQ, i_, j_, k_, vec3, vec8
from dqrobotics.robot_modeling import DQ_Kinematics
from dqrobotics.utils import DQ_Geometry

from controller import distances as dist
from controller import dq
from controller.primitives import (
    Point,
    line_from_frame,
    plane_from_frame,
    point_jacobian,
    rotation_jacobian,
    segment_from_points,
    translation_jacobian,
)

from . import reference_distances as rd
from .chain import RandomChain, finite_difference
from .test_distances import canonical_segments

TOL = 1e-9
AXES = {"i": (i_, np.array([1.0, 0.0, 0.0])), "j": (j_, np.array([0.0, 1.0, 0.0])),
        "k": (k_, np.array([0.0, 0.0, 1.0]))}


def close(a, b, tol=TOL):
    """Equal to tol; DQ Robotics returns 1 x n rows where ours are (n,)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.size == b.size, (a.shape, b.shape)
    np.testing.assert_allclose(a.reshape(b.shape), b, rtol=tol, atol=tol)


def P3(v):
    """A point / vector as a pure DQ quaternion."""
    return DQ(dq.vec4(v))


def DL(l, m):
    """A Pluecker line l + eps m as a DQ."""
    return DQ(dq.vec8(l, m))


def DP(n, d):
    """A plane n + eps d as a DQ (d is the real part of the dual)."""
    return DQ(np.concatenate([[0.0], n, [d, 0.0, 0.0, 0.0]]))


def pose_jacobian(r, t, J_t, J_r):
    return np.vstack([J_r, 0.5 * (dq.haminus4(r)[:, 1:] @ J_t + dq.hamiplus4(dq.vec4(t)) @ J_r)])


class Frame:
    """Our primitives and DQ Robotics' pose and pose Jacobian at one configuration."""

    def __init__(self, chain, q):
        self.chain, self.q = chain, q
        self.t, self.R, self.J6 = chain.frame(q)
        self.r = dq.quaternion_from_matrix(self.R)
        self.J_t = translation_jacobian(self.J6)
        self.J_r = rotation_jacobian(self.r, self.J6)
        self.J_x = pose_jacobian(self.r, self.t, self.J_t, self.J_r)
        self.x = DQ(dq.pose(self.r, self.t))
        self.point = Point(self.t, self.J_t)


CHAINS = [RandomChain(6, 51), RandomChain(7, 52, base=np.array([0.5, -0.2, 0.3])), RandomChain(8, 53)]


@pytest.fixture(params=[(c, k) for c in CHAINS for k in range(3)], ids=lambda p: f"n{p[0].n}-q{p[1]}")
def frame(request):
    chain, k = request.param
    rng = np.random.default_rng(600 + 10 * chain.n + k)
    return Frame(chain, chain.random_q(rng))


@pytest.fixture
def rng(frame):
    return np.random.default_rng(int(abs(frame.q[0]) * 1e6))


# --- primitive Jacobians ----------------------------------------------------------------


def test_our_pose_jacobian_matches_finite_differences_of_the_pose(frame):
    # the oracle inputs are only as good as J_x: check it against the kinematics
    def x_of(q):
        t, R, _ = frame.chain.frame(q)
        r = dq.quaternion_from_matrix(R)
        return dq.pose(r if r @ frame.r >= 0 else -r, t)

    np.testing.assert_allclose(frame.J_x, finite_difference(x_of, frame.q), atol=1e-6)
    close(vec8(frame.x), dq.pose(frame.r, frame.t))


def test_translation_and_rotation_jacobians_match_dqrobotics(frame):
    Jt = DQ_Kinematics.translation_jacobian(frame.J_x, frame.x)
    assert Jt.shape == (4, frame.chain.n)
    close(Jt[0], np.zeros(frame.chain.n))
    close(Jt[1:], frame.J_t)
    close(DQ_Kinematics.rotation_jacobian(frame.J_x), frame.J_r)
    close(vec3(frame.x.translation()), frame.t)


@pytest.mark.parametrize("axis", ["i", "j", "k"])
def test_line_jacobian_matches_dqrobotics(frame, axis):
    dq_axis, v = AXES[axis]
    line = line_from_frame(frame.t, frame.R, frame.J6, v)
    J = DQ_Kinematics.line_jacobian(frame.J_x, frame.x, dq_axis)
    # the direction is the frame axis rotated by the pose: P(x l x*) = r l r*
    close(vec3((frame.x * dq_axis * frame.x.conj()).P()), line.l)
    assert J.shape == (8, frame.chain.n)
    close(J[0], np.zeros(frame.chain.n))
    close(J[4], np.zeros(frame.chain.n))
    close(J[1:4], line.J_l)
    close(J[5:8], line.J_m)


@pytest.mark.parametrize("axis", ["i", "j", "k"])
def test_plane_jacobian_matches_dqrobotics(frame, axis):
    dq_axis, v = AXES[axis]
    plane = plane_from_frame(frame.t, frame.R, frame.J6, v)
    J = DQ_Kinematics.plane_jacobian(frame.J_x, frame.x, dq_axis)
    assert J.shape == (8, frame.chain.n)
    close(J[0], np.zeros(frame.chain.n))
    close(J[1:4], plane.J_n)
    close(J[4], plane.J_dpi)
    close(J[5:8], np.zeros((3, frame.chain.n)))


# --- helpers for DQ Robotics' Jacobians of our primitives ----------------------------------


def dq_line(frame):
    line = line_from_frame(frame.t, frame.R, frame.J6, AXES["k"][1])
    return line, DL(line.l, line.m), DQ_Kinematics.line_jacobian(frame.J_x, frame.x, k_)


def dq_plane(frame):
    plane = plane_from_frame(frame.t, frame.R, frame.J6, AXES["k"][1])
    return plane, DP(plane.n, plane.d_pi), DQ_Kinematics.plane_jacobian(frame.J_x, frame.x, k_)


def workspace_line(rng, away_from=None):
    """A random workspace line and a velocity keeping it a unit Pluecker line."""
    while True:
        l, m = dq.line(rng.normal(size=3), rng.uniform(-0.5, 0.5, 3))
        if away_from is None or np.linalg.norm(np.cross(l, away_from)) > 0.2:
            break
    l_dot = np.cross(rng.normal(size=3), l)
    m_dot = rng.normal(size=3)
    m_dot -= (l @ m_dot + l_dot @ m) * l  # d/dt <l, m> = 0
    return l, m, l_dot, m_dot


def workspace_plane(rng):
    n, d = dq.plane(rng.normal(size=3), rng.uniform(-0.5, 0.5, 3))
    return n, float(d), np.cross(rng.normal(size=3), n), float(rng.normal())


# --- distances, Jacobians and residuals ----------------------------------------------------


def test_point_to_point_matches_dqrobotics(frame, rng):
    p, p_dot = rng.uniform(-0.5, 0.5, 3), rng.normal(size=3)
    ours = rd.point_to_point(frame.point, p, p_dot)
    Jt = DQ_Kinematics.translation_jacobian(frame.J_x, frame.x)
    close(DQ_Geometry.point_to_point_squared_distance(P3(frame.t), P3(p)), ours.D)
    close(DQ_Kinematics.point_to_point_distance_jacobian(Jt, P3(frame.t), P3(p)), ours.J)
    close(DQ_Kinematics.point_to_point_residual(P3(frame.t), P3(p), P3(p_dot)), ours.zeta)
    assert abs(ours.zeta) > 1e-6


def test_point_to_line_matches_dqrobotics(frame, rng):
    l, m, l_dot, m_dot = workspace_line(rng)
    ours = rd.point_to_line(frame.point, l, m, l_dot, m_dot)
    Jt = DQ_Kinematics.translation_jacobian(frame.J_x, frame.x)
    close(DQ_Geometry.point_to_line_squared_distance(P3(frame.t), DL(l, m)), ours.D)
    close(DQ_Kinematics.point_to_line_distance_jacobian(Jt, P3(frame.t), DL(l, m)), ours.J)
    close(DQ_Kinematics.point_to_line_residual(P3(frame.t), DL(l, m), DL(l_dot, m_dot)), ours.zeta)
    assert abs(ours.zeta) > 1e-6


def test_line_to_point_matches_dqrobotics(frame, rng):
    line, L, J_line = dq_line(frame)
    p, p_dot = rng.uniform(-0.5, 0.5, 3), rng.normal(size=3)
    ours = rd.line_to_point(line, p, p_dot)
    close(DQ_Geometry.point_to_line_squared_distance(P3(p), L), ours.D)
    close(DQ_Kinematics.line_to_point_distance_jacobian(J_line, L, P3(p)), ours.J)
    close(DQ_Kinematics.line_to_point_residual(L, P3(p), P3(p_dot)), ours.zeta)
    assert abs(ours.zeta) > 1e-6


def test_line_to_line_matches_dqrobotics(frame, rng):
    line, L, J_line = dq_line(frame)
    l2, m2, l2_dot, m2_dot = workspace_line(rng, away_from=line.l)
    ours = rd.line_to_line(line, l2, m2, l2_dot, m2_dot)
    close(DQ_Geometry.line_to_line_squared_distance(L, DL(l2, m2)), ours.D)
    close(DQ_Kinematics.line_to_line_distance_jacobian(J_line, L, DL(l2, m2)), ours.J)
    close(DQ_Kinematics.line_to_line_residual(L, DL(l2, m2), DL(l2_dot, m2_dot)), ours.zeta)
    assert abs(ours.zeta) > 1e-6


def test_point_to_plane_matches_dqrobotics(frame, rng):
    n, d, n_dot, d_dot = workspace_plane(rng)
    ours = rd.point_to_plane(frame.point, n, d, n_dot, d_dot)
    Jt = DQ_Kinematics.translation_jacobian(frame.J_x, frame.x)
    # signed and not squared in both libraries
    close(DQ_Geometry.point_to_plane_distance(P3(frame.t), DP(n, d)), ours.D)
    close(DQ_Geometry.point_to_plane_distance(P3(frame.t), DP(-n, -d)), -ours.D)
    close(DQ_Kinematics.point_to_plane_distance_jacobian(Jt, P3(frame.t), DP(n, d)), ours.J)
    close(DQ_Kinematics.point_to_plane_residual(P3(frame.t), DP(n_dot, d_dot)), ours.zeta)


def test_plane_to_point_matches_dqrobotics(frame, rng):
    plane, Pi, J_plane = dq_plane(frame)
    p, p_dot = rng.uniform(-0.5, 0.5, 3), rng.normal(size=3)
    ours = rd.plane_to_point(plane, p, p_dot)
    close(DQ_Geometry.point_to_plane_distance(P3(p), Pi), ours.D)
    close(DQ_Kinematics.plane_to_point_distance_jacobian(J_plane, P3(p)), ours.J)
    close(DQ_Kinematics.plane_to_point_residual(Pi, P3(p_dot)), ours.zeta)


# --- two robots' lines and segments ------------------------------------------------------------

PAIR_CHAINS = (RandomChain(7, 61), RandomChain(6, 62, base=np.array([0.3, 0.1, 0.0])))


def pair_frames(k):
    c1, c2 = PAIR_CHAINS
    rng = np.random.default_rng(700 + k)
    while True:
        f1, f2 = Frame(c1, c1.random_q(rng)), Frame(c2, c2.random_q(rng))
        if abs(f1.R[:, 2] @ f2.R[:, 2]) < 0.95:  # shafts away from parallel
            return f1, f2


@pytest.mark.parametrize("k", range(4))
def test_line_to_line_pair_jacobians_match_dqrobotics_for_each_robot(k):
    f1, f2 = pair_frames(k)
    l1, L1, J1 = dq_line(f1)
    l2, L2, J2 = dq_line(f2)
    ours = rd.line_to_line_pair(l1, l2)
    close(DQ_Geometry.line_to_line_squared_distance(L1, L2), ours.D)
    # each robot's Jacobian is DQ Robotics' with the other robot's line held fixed
    close(DQ_Kinematics.line_to_line_distance_jacobian(J1, L1, L2), ours.J1)
    close(DQ_Kinematics.line_to_line_distance_jacobian(J2, L2, L1), ours.J2)


@pytest.mark.parametrize("k", range(4))
def test_point_to_line_pair_jacobians_match_dqrobotics_for_each_robot(k):
    f1, f2 = pair_frames(k)
    l2, L2, J_l2 = dq_line(f2)
    ours = rd.point_to_line_pair(f1.point, l2)
    Jt1 = DQ_Kinematics.translation_jacobian(f1.J_x, f1.x)
    close(DQ_Kinematics.point_to_line_distance_jacobian(Jt1, P3(f1.t), L2), ours.J1)
    close(DQ_Kinematics.line_to_point_distance_jacobian(J_l2, L2, P3(f1.t)), ours.J2)
    pp = rd.point_to_point_pair(f1.point, f2.point)
    Jt2 = DQ_Kinematics.translation_jacobian(f2.J_x, f2.x)
    close(DQ_Kinematics.point_to_point_distance_jacobian(Jt1, P3(f1.t), P3(f2.t)), pp.J1)
    close(DQ_Kinematics.point_to_point_distance_jacobian(Jt2, P3(f2.t), P3(f1.t)), pp.J2)


def T4(J_t):
    return np.vstack([np.zeros((1, J_t.shape[1])), J_t])


def L8(line):
    z = np.zeros((1, line.J_l.shape[1]))
    return np.vstack([z, line.J_l, z, line.J_m])


def attached_segment(frame, oa, ob):
    a = frame.t + frame.R @ oa
    b = frame.t + frame.R @ ob
    return segment_from_points(Point(a, point_jacobian(frame.t, frame.J6, a)),
                               Point(b, point_jacobian(frame.t, frame.J6, b)))


def dq_segment_args(seg):
    return DL(seg.line.l, seg.line.m), P3(seg.a.t), P3(seg.b.t)


def check_segments_against_dqrobotics(s1, s2):
    ours = rd.segment_to_segment_pair(s1, s2)
    D = DQ_Geometry.line_segment_to_line_segment_squared_distance(*dq_segment_args(s1), *dq_segment_args(s2))
    close(D, ours.D)
    c1, c2 = DQ_Geometry.closest_points_between_line_segments(*dq_segment_args(s1), *dq_segment_args(s2))
    s, u = dist.closest_segment_parameters(s1.a.t, s1.b.t, s2.a.t, s2.b.t)
    close(s1.a.t + s * (s1.b.t - s1.a.t), vec3(c1))
    close(s2.a.t + u * (s2.b.t - s2.a.t), vec3(c2))
    # DQ Robotics' Jacobian is robot 1's, with segment 2 a fixed workspace segment
    J1 = DQ_Kinematics.line_segment_to_line_segment_distance_jacobian(
        L8(s1.line), T4(s1.a.J_t), T4(s1.b.J_t), *dq_segment_args(s1), *dq_segment_args(s2)
    )
    close(J1, ours.J1)
    # and robot 2's Jacobian with the roles swapped
    J2 = DQ_Kinematics.line_segment_to_line_segment_distance_jacobian(
        L8(s2.line), T4(s2.a.J_t), T4(s2.b.J_t), *dq_segment_args(s2), *dq_segment_args(s1)
    )
    close(J2, ours.J2)
    return ours


def random_rotation(rng):
    r = rng.normal(size=4)
    return dq.rotation_matrix(r / np.linalg.norm(r))



@pytest.mark.parametrize("case", ["line-line", "point-line", "line-point", "point-point"])
def test_segment_to_segment_matches_dqrobotics_in_each_closest_feature_case(case):
    rng = np.random.default_rng(800)
    for k in range(3):
        f1, f2 = pair_frames(k)
        R, c = random_rotation(rng), rng.uniform(-0.3, 0.3, 3)
        a1, b1, a2, b2 = (c + R @ p for p in canonical_segments(case))
        s1 = attached_segment(f1, f1.R.T @ (a1 - f1.t), f1.R.T @ (b1 - f1.t))
        s2 = attached_segment(f2, f2.R.T @ (a2 - f2.t), f2.R.T @ (b2 - f2.t))
        assert check_segments_against_dqrobotics(s1, s2).feature == case


@pytest.mark.parametrize("k", range(6))
def test_segment_to_segment_matches_dqrobotics_for_random_shafts(k):
    f1, f2 = pair_frames(k)
    rng = np.random.default_rng(900 + k)
    s1 = attached_segment(f1, rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.2, 0.2, 3))
    s2 = attached_segment(f2, rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.2, 0.2, 3))
    check_segments_against_dqrobotics(s1, s2)


def test_coplanar_segments_that_do_not_touch_agree_with_dqrobotics():
    f1, f2 = pair_frames(0)
    R, c = random_rotation(np.random.default_rng(901)), np.array([0.1, 0.2, -0.1])
    a1, b1 = c, c + R @ np.array([0.1, 0.0, 0.0])
    a2, b2 = c + R @ np.array([0.2, -0.05, 0.0]), c + R @ np.array([0.2, 0.07, 0.0])
    s1 = attached_segment(f1, f1.R.T @ (a1 - f1.t), f1.R.T @ (b1 - f1.t))
    s2 = attached_segment(f2, f2.R.T @ (a2 - f2.t), f2.R.T @ (b2 - f2.t))
    ours = check_segments_against_dqrobotics(s1, s2)
    close(ours.D, 0.01)
    close(DQ_Geometry.line_to_line_squared_distance(DL(s1.line.l, s1.line.m), DL(s2.line.l, s2.line.m)), 0.0)
