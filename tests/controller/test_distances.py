"""Distances, distance Jacobians and residuals (controller.distances) and the VFI
rows built on them (controller.constraints).

Jacobians are checked by central differences in q of an independently computed
distance; residuals by central differences in time of the workspace motion alone
(q fixed); segment closest points against brute-force minimisation.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controller import distances as dist
from controller.constraints import (
    Cuboid,
    LineToPoint,
    PointToPlane,
    PointToPoint,
    ShaftToShaft,
    TipToTip,
)
from controller.dq import rotation_matrix
from controller.primitives import Point, plane_from_frame, point_jacobian, segment_from_points

from . import reference_distances as rd
from .chain import RandomChain, finite_difference
from .reference_rows import measure as reference_measure

ATOL = 1e-6
RTOL = 1e-6
H_TIME = 1e-6


# --- independent geometry ------------------------------------------------------------


def point_on_line(l, m):
    """The point of line l + eps m closest to the origin (unit l): l x m."""
    return np.cross(l, m)


def point_line_sq(t, l, m):
    """Squared distance from point t to the line, by projection."""
    e = t - point_on_line(l, m)
    e = e - (e @ l) * l / (l @ l)
    return float(e @ e)


def line_line_sq(l1, m1, l2, m2):
    """Squared distance between infinite lines from their common perpendicular."""
    p1, p2 = point_on_line(l1, m1), point_on_line(l2, m2)
    n = np.cross(l1, l2)
    if np.linalg.norm(n) > 1e-9:
        return float(((p2 - p1) @ n) ** 2 / (n @ n))
    return point_line_sq(p2, l1, m1)


def point_segment_sq(p, a, b):
    d = b - a
    u = min(max(float((p - a) @ d / (d @ d)), 0.0), 1.0)
    e = p - (a + u * d)
    return float(e @ e)


def segment_segment_sq(a1, b1, a2, b2):
    """Exact squared segment distance: the minimum of a convex quadratic on [0,1]^2
    is at the interior critical point or on an edge (an end against a segment)."""
    cands = [
        point_segment_sq(a1, a2, b2),
        point_segment_sq(b1, a2, b2),
        point_segment_sq(a2, a1, b1),
        point_segment_sq(b2, a1, b1),
    ]
    d1, d2, r = b1 - a1, b2 - a2, a1 - a2
    M = np.array([[d1 @ d1, -d1 @ d2], [-d1 @ d2, d2 @ d2]])
    if abs(np.linalg.det(M)) > 1e-12 * (d1 @ d1) * (d2 @ d2):
        s, u = np.linalg.solve(M, [-d1 @ r, d2 @ r])
        if 0.0 < s < 1.0 and 0.0 < u < 1.0:
            e = r + s * d1 - u * d2
            cands.append(float(e @ e))
    return min(cands)


def random_rotation(rng):
    r = rng.normal(size=4)
    return rotation_matrix(r / np.linalg.norm(r))


def unit(v):
    return v / np.linalg.norm(v)


def assert_jacobian(J, J_fd, atol=ATOL, rtol=RTOL):
    J = np.asarray(J)
    assert J.shape == np.asarray(J_fd).shape
    assert np.all(np.isfinite(J))
    np.testing.assert_allclose(J, J_fd, rtol=rtol, atol=atol)


def time_derivative(f, h=H_TIME):
    return (f(h) - f(-h)) / (2 * h)


# --- fixtures ------------------------------------------------------------------------

CHAINS = [(6, 31, None), (7, 32, np.array([0.3, -0.2, 0.4]))]


@pytest.fixture(params=CHAINS, ids=lambda c: f"n{c[0]}-seed{c[1]}")
def chain(request):
    n, seed, base = request.param
    return RandomChain(n, seed, base=base)


@pytest.fixture
def two_chains():
    return RandomChain(7, 41), RandomChain(6, 42, base=np.array([0.35, 0.1, -0.1]))


def qs(chain, k=3, seed=0):
    rng = np.random.default_rng(seed + 97 * chain.n)
    return [chain.random_q(rng) for _ in range(k)]


def tip(chain, q):
    return chain.kinematics(q).tip


def moving_line(rng):
    """A workspace line moving with known velocity: p(tau) = p + tau v, l(tau) = unit(l + tau w)."""
    p, v = rng.uniform(-0.5, 0.5, 3), rng.normal(size=3)
    l, w = unit(rng.normal(size=3)), rng.normal(size=3)

    def at(tau):
        lt = unit(l + tau * w)
        return lt, np.cross(p + tau * v, lt)

    l_dot = w - (w @ l) * l
    m_dot = np.cross(v, l) + np.cross(p, l_dot)
    l0, m0 = at(0.0)
    return l0, m0, l_dot, m_dot, at


def moving_point(rng):
    p, v = rng.uniform(-0.5, 0.5, 3), rng.normal(size=3)
    return p, v, (lambda tau: p + tau * v)


def moving_plane(rng):
    n, w = unit(rng.normal(size=3)), rng.normal(size=3)
    d, dd = rng.uniform(-0.5, 0.5), rng.normal()

    def at(tau):
        return unit(n + tau * w), d + tau * dd

    return n, d, w - (w @ n) * n, dd, at


# --- robot primitive against workspace primitive ---------------------------------------


def test_point_to_point_distance_jacobian_and_residual(chain):
    rng = np.random.default_rng(1)
    for q in qs(chain):
        p, p_dot, p_at = moving_point(rng)
        pt = tip(chain, q)
        out = rd.point_to_point(pt, p, p_dot)

        def D_of(x, pp=p):
            return float(np.sum((tip(chain, x).t - pp) ** 2))

        assert out.D == pytest.approx(D_of(q), abs=1e-14)
        assert_jacobian(out.J, finite_difference(D_of, q))
        zeta_fd = time_derivative(lambda tau: float(np.sum((pt.t - p_at(tau)) ** 2)))
        assert out.zeta == pytest.approx(zeta_fd, abs=1e-7)
        assert abs(out.zeta) > 1e-3  # the workspace motion does change D


def test_point_to_point_residual_is_zero_for_a_static_point(chain):
    q = qs(chain)[0]
    assert rd.point_to_point(tip(chain, q), np.array([0.1, 0.2, 0.3])).zeta == 0.0


def test_point_to_line_distance_jacobian_and_residual(chain):
    rng = np.random.default_rng(2)
    for q in qs(chain):
        l, m, l_dot, m_dot, at = moving_line(rng)
        pt = tip(chain, q)
        out = rd.point_to_line(pt, l, m, l_dot, m_dot)

        def D_of(x):
            return point_line_sq(tip(chain, x).t, l, m)

        assert out.D == pytest.approx(D_of(q), abs=1e-12)
        assert_jacobian(out.J, finite_difference(D_of, q))
        zeta_fd = time_derivative(lambda tau: point_line_sq(pt.t, *at(tau)))
        assert out.zeta == pytest.approx(zeta_fd, abs=1e-7)


def test_line_to_point_distance_jacobian_and_residual(chain):
    rng = np.random.default_rng(3)
    for q in qs(chain):
        p, p_dot, p_at = moving_point(rng)
        line = chain.shaft_line(q)
        out = rd.line_to_point(line, p, p_dot)

        def D_of(x):
            lx = chain.shaft_line(x)
            return point_line_sq(p, lx.l, lx.m)

        assert out.D == pytest.approx(D_of(q), abs=1e-12)
        assert_jacobian(out.J, finite_difference(D_of, q))
        zeta_fd = time_derivative(lambda tau: point_line_sq(p_at(tau), line.l, line.m))
        assert out.zeta == pytest.approx(zeta_fd, abs=1e-7)
        assert abs(out.zeta) > 1e-4


def test_line_to_line_distance_jacobian_and_residual(chain):
    rng = np.random.default_rng(4)
    for q in qs(chain):
        l2, m2, l2_dot, m2_dot, at = moving_line(rng)
        line = chain.shaft_line(q)
        assert np.linalg.norm(np.cross(line.l, l2)) > 0.1  # well away from parallel
        out = rd.line_to_line(line, l2, m2, l2_dot, m2_dot)

        def D_of(x):
            lx = chain.shaft_line(x)
            return line_line_sq(lx.l, lx.m, l2, m2)

        assert out.D == pytest.approx(D_of(q), abs=1e-12)
        assert_jacobian(out.J, finite_difference(D_of, q))
        zeta_fd = time_derivative(lambda tau: line_line_sq(line.l, line.m, *at(tau)))
        assert out.zeta == pytest.approx(zeta_fd, abs=1e-6, rel=1e-6)


def test_point_to_plane_signed_distance_jacobian_and_residual(chain):
    rng = np.random.default_rng(5)
    for q in qs(chain):
        n, d_pi, n_dot, d_pi_dot, at = moving_plane(rng)
        pt = tip(chain, q)
        out = rd.point_to_plane(pt, n, d_pi, n_dot, d_pi_dot)

        def D_of(x):
            return float(tip(chain, x).t @ n - d_pi)

        # signed, not squared: the distance of the orthogonal projection along n
        foot = pt.t - out.D * n
        assert foot @ n == pytest.approx(d_pi, abs=1e-12)
        assert out.D == pytest.approx(D_of(q), abs=1e-14)
        assert_jacobian(out.J, finite_difference(D_of, q))
        zeta_fd = time_derivative(lambda tau: float(pt.t @ at(tau)[0] - at(tau)[1]))
        assert out.zeta == pytest.approx(zeta_fd, abs=1e-7)


def test_point_to_plane_distance_is_negative_behind_the_plane(chain):
    q = qs(chain)[0]
    pt = tip(chain, q)
    n = np.array([0.0, 0.0, 1.0])
    assert rd.point_to_plane(pt, n, pt.t[2] + 0.25).D == pytest.approx(-0.25, abs=1e-14)
    assert rd.point_to_plane(pt, n, pt.t[2] - 0.25).D == pytest.approx(0.25, abs=1e-14)


def test_plane_to_point_signed_distance_jacobian_and_residual(chain):
    rng = np.random.default_rng(6)
    for q in qs(chain):
        axis = unit(rng.normal(size=3))
        p, p_dot, p_at = moving_point(rng)

        def plane_of(x):
            t, R, J6 = chain.frame(x)
            return plane_from_frame(t, R, J6, axis)

        pl = plane_of(q)
        out = rd.plane_to_point(pl, p, p_dot)

        def D_of(x):
            return float(p @ plane_of(x).n - plane_of(x).d_pi)

        assert out.D == pytest.approx(D_of(q), abs=1e-14)
        assert_jacobian(out.J, finite_difference(D_of, q))
        zeta_fd = time_derivative(lambda tau: float(p_at(tau) @ pl.n - pl.d_pi))
        assert out.zeta == pytest.approx(zeta_fd, abs=1e-7)


# --- primitives on two robots ------------------------------------------------------------


def pair_fd(D_of, q1, q2):
    return finite_difference(lambda x: D_of(x, q2), q1), finite_difference(lambda y: D_of(q1, y), q2)


def test_point_to_point_pair_jacobians_of_both_robots(two_chains):
    c1, c2 = two_chains
    for q1, q2 in zip(qs(c1), qs(c2, seed=1)):
        out = rd.point_to_point_pair(tip(c1, q1), tip(c2, q2))

        def D_of(x, y):
            return float(np.sum((tip(c1, x).t - tip(c2, y).t) ** 2))

        assert out.D == pytest.approx(D_of(q1, q2), abs=1e-14)
        J1, J2 = pair_fd(D_of, q1, q2)
        assert out.J1.shape == (c1.n,) and out.J2.shape == (c2.n,)
        assert_jacobian(out.J1, J1)
        assert_jacobian(out.J2, J2)
        assert out.feature == "point-point"


def test_point_to_line_pair_jacobians_of_both_robots(two_chains):
    c1, c2 = two_chains
    for q1, q2 in zip(qs(c1), qs(c2, seed=1)):
        out = rd.point_to_line_pair(tip(c1, q1), c2.shaft_line(q2))

        def D_of(x, y):
            ln = c2.shaft_line(y)
            return point_line_sq(tip(c1, x).t, ln.l, ln.m)

        assert out.D == pytest.approx(D_of(q1, q2), abs=1e-12)
        J1, J2 = pair_fd(D_of, q1, q2)
        assert_jacobian(out.J1, J1)
        assert_jacobian(out.J2, J2)


def test_line_to_line_pair_jacobians_of_both_robots(two_chains):
    c1, c2 = two_chains
    for q1, q2 in zip(qs(c1), qs(c2, seed=1)):
        L1, L2 = c1.shaft_line(q1), c2.shaft_line(q2)
        assert np.linalg.norm(np.cross(L1.l, L2.l)) > 0.1
        out = rd.line_to_line_pair(L1, L2)

        def D_of(x, y):
            a, b = c1.shaft_line(x), c2.shaft_line(y)
            return line_line_sq(a.l, a.m, b.l, b.m)

        assert out.D == pytest.approx(D_of(q1, q2), abs=1e-12)
        J1, J2 = pair_fd(D_of, q1, q2)
        assert_jacobian(out.J1, J1)
        assert_jacobian(out.J2, J2)


# --- line-line: parallel and near-parallel ----------------------------------------------------


def offset_lines(rng, angle, d, shift):
    """Two lines whose common perpendicular has length d: line 1 along x through c,
    line 2 through c + d z along (cos a, sin a, 0), both in a random world frame."""
    R = random_rotation(rng)
    c = rng.uniform(-0.5, 0.5, 3)
    l1 = R @ np.array([1.0, 0.0, 0.0])
    l2 = R @ np.array([np.cos(angle), np.sin(angle), 0.0])
    p1 = c
    p2 = c + R @ np.array([0.0, 0.0, d]) + shift * l2
    return l1, np.cross(p1, l1), l2, np.cross(p2, l2), p1, p2


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["parallel", "antiparallel"])
def test_exactly_parallel_lines_use_the_parallel_distance(sign):
    rng = np.random.default_rng(8)
    for _ in range(5):
        R = random_rotation(rng)
        l = R[:, 0]
        p1 = rng.uniform(-0.5, 0.5, 3)
        p2 = p1 + rng.uniform(-0.2, 0.2) * l + R @ np.array([0.0, rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)])
        l2 = sign * l
        D, g_l1, g_m1, g_l2, g_m2, parallel = dist.line_line_gradient(l, np.cross(p1, l), l2, np.cross(p2, l2))
        true = np.linalg.norm(np.cross(p2 - p1, l)) ** 2  # perpendicular offset, independently
        assert parallel
        assert D == pytest.approx(true, abs=1e-14)
        for g in (g_l1, g_m1, g_l2, g_m2):
            assert np.all(np.isfinite(g))


def test_parallel_distance_gradient_matches_finite_differences_of_the_parallel_formula():
    # For lines kept parallel the distance moves with the moments only: dD/dm by FD
    rng = np.random.default_rng(9)
    l = unit(rng.normal(size=3))
    p1, p2 = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3)
    m1, m2 = np.cross(p1, l), np.cross(p2, l)
    _, _, g_m1, _, g_m2, parallel = dist.line_line_gradient(l, m1, l, m2)
    assert parallel
    for k in range(3):
        # move a point of the line along k: dm = e_k x l, keeps the Pluecker condition
        dm = np.cross(np.eye(3)[k], l)
        h = 1e-6
        fd1 = (dist.line_line_gradient(l, m1 + h * dm, l, m2)[0]
               - dist.line_line_gradient(l, m1 - h * dm, l, m2)[0]) / (2 * h)
        fd2 = (dist.line_line_gradient(l, m1, l, m2 + h * dm)[0]
               - dist.line_line_gradient(l, m1, l, m2 - h * dm)[0]) / (2 * h)
        assert g_m1 @ dm == pytest.approx(fd1, abs=1e-8)
        assert g_m2 @ dm == pytest.approx(fd2, abs=1e-8)


def test_parallel_branch_gradients_are_those_of_the_dual_part_of_l1_cross_l2():
    # D = ||l1 x m2 + m1 x l2||^2 at parallel lines: FD of that formula, written here,
    # in all 12 parameters (steps small enough to stay below PARALLEL_TOLERANCE)
    rng = np.random.default_rng(23)
    for sign in (1.0, -1.0):
        l = unit(rng.normal(size=3))
        p1, p2 = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3)
        x0 = np.concatenate([l, np.cross(p1, l), sign * l, np.cross(p2, sign * l)])

        def f(x):
            l1, m1, l2, m2 = x[:3], x[3:6], x[6:9], x[9:]
            w = np.cross(l1, m2) + np.cross(m1, l2)
            return float(w @ w)

        D, g_l1, g_m1, g_l2, g_m2, parallel = dist.line_line_gradient(*np.split(x0, 4))
        assert parallel and D == pytest.approx(f(x0), abs=1e-15)
        h = 1e-8
        fd = np.array([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(12)])
        np.testing.assert_allclose(np.concatenate([g_l1, g_m1, g_l2, g_m2]), fd, atol=1e-7)


@pytest.mark.parametrize("angle", [1e-4, 1e-3, 1e-7])
def test_near_parallel_lines_give_a_finite_distance_close_to_the_true_one(angle):
    rng = np.random.default_rng(10)
    for _ in range(5):
        d = rng.uniform(0.01, 0.1)
        l1, m1, l2, m2, p1, p2 = offset_lines(rng, angle, d, rng.uniform(-0.2, 0.2))
        D, *grads, parallel = dist.line_line_gradient(l1, m1, l2, m2)
        assert np.isfinite(D) and all(np.all(np.isfinite(g)) for g in grads)
        # the infinite lines are d apart; beyond the parallel tolerance the general formula
        # is exact, below it the parallel formula is off by at most |p| * angle
        tol = (1e-6 * d if angle ** 2 >= dist.PARALLEL_TOLERANCE
               else 2 * angle * (1 + np.linalg.norm(p1) + np.linalg.norm(p2)))
        assert np.sqrt(D) == pytest.approx(d, abs=tol)
        assert parallel == (angle ** 2 < dist.PARALLEL_TOLERANCE)


# --- segments: closest points --------------------------------------------------------------


def brute_force_segment_sq(a1, b1, a2, b2, n=101):
    """Dense grid over (s, u) in [0, 1]^2 (the closest points may not be worse than
    any grid point), and the refined minimum: f(s) = min_u ||c1(s) - c2(u)||^2 with
    the inner minimum exact is convex, so a ternary search over s reaches it."""
    g = np.linspace(0.0, 1.0, n)
    d1, d2 = b1 - a1, b2 - a2
    P = a1 + g[:, None, None] * d1 - (a2 + g[None, :, None] * d2)
    grid = np.sum(P * P, -1)

    def f(s):
        return point_segment_sq(a1 + s * d1, a2, b2)

    # f is convex on all of [0, 1]: search the whole interval (a grid bracket can
    # miss the minimiser of the nearly flat f of nearly parallel segments)
    lo, hi = 0.0, 1.0
    for _ in range(200):
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        if f(m1) <= f(m2):
            hi = m2
        else:
            lo = m1
    return float(grid.min()), min(f(lo), f(hi), float(grid.min()))


def seg_points(s, u, a1, b1, a2, b2):
    return a1 + s * (b1 - a1), a2 + u * (b2 - a2)


def check_closest(a1, b1, a2, b2):
    s, u = dist.closest_segment_parameters(a1, b1, a2, b2)
    assert 0.0 <= s <= 1.0 and 0.0 <= u <= 1.0
    c1, c2 = seg_points(s, u, a1, b1, a2, b2)
    D = float(np.sum((c1 - c2) ** 2))
    grid_min, refined = brute_force_segment_sq(a1, b1, a2, b2)
    assert D <= grid_min + 1e-12
    assert D == pytest.approx(refined, abs=1e-9)
    assert D == pytest.approx(segment_segment_sq(a1, b1, a2, b2), abs=1e-12)
    return s, u, D


pts = arrays(np.float64, 3, elements=st.floats(-1.0, 1.0, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(pts, pts, pts, pts)
def test_closest_segment_parameters_minimise_the_distance(a1, b1, a2, b2):
    if np.linalg.norm(b1 - a1) < 1e-2 or np.linalg.norm(b2 - a2) < 1e-2:
        b1 = a1 + np.array([0.3, 0.1, 0.0])
        b2 = a2 + np.array([0.0, 0.2, 0.4])
    check_closest(a1, b1, a2, b2)


@settings(max_examples=40, deadline=None)
@given(pts, pts, pts, st.floats(-2.0, 2.0).filter(lambda k: abs(k) > 0.05))
def test_closest_segment_parameters_of_parallel_segments(a1, d, a2, k):
    if np.linalg.norm(d) < 1e-2:
        d = np.array([0.5, 0.0, 0.0])
    # exactly parallel (or antiparallel) segments, overlapping or not
    check_closest(a1, a1 + d, a2, a2 + k * d)


@settings(max_examples=40, deadline=None)
@given(pts, pts, pts, st.floats(0.05, 0.95), st.floats(0.05, 0.95))
def test_closest_segment_parameters_of_crossing_segments(c, d1, d2, s0, u0):
    if np.linalg.norm(np.cross(d1, d2)) < 1e-2:
        d1, d2 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.3])
    a1, a2 = c - s0 * d1, c - u0 * d2
    s, u, D = check_closest(a1, a1 + d1, a2, a2 + d2)
    assert D == pytest.approx(0.0, abs=1e-12)
    assert (s, u) == pytest.approx((s0, u0), abs=1e-6)


# --- segments on two robots: each closest-feature case ---------------------------------------


def attach(chain, q, a_world, b_world):
    """Segment with ends rigidly attached to the chain's tool frame, placed at a_world,
    b_world at configuration q. Returns a function of q giving the Segment."""
    t, R, _ = chain.frame(q)
    oa, ob = R.T @ (a_world - t), R.T @ (b_world - t)

    def seg_of(x):
        tx, Rx, J6 = chain.frame(x)
        a, b = tx + Rx @ oa, tx + Rx @ ob
        return segment_from_points(Point(a, point_jacobian(tx, J6, a)), Point(b, point_jacobian(tx, J6, b)))

    return seg_of


def canonical_segments(case):
    dz = unit(np.array([0.3, 0.2, 1.0]))
    if case == "line-line":
        return (np.array([-0.1, 0.0, 0.0]), np.array([0.12, 0.01, 0.0]),
                np.array([0.01, -0.1, 0.05]), np.array([0.02, 0.11, 0.06]))
    if case == "point-line":
        a1 = np.array([0.01, 0.02, 0.05])
        return a1, a1 + 0.2 * dz, np.array([-0.1, 0.0, 0.0]), np.array([0.1, 0.01, 0.0])
    if case == "line-point":
        a2 = np.array([0.01, 0.02, 0.05])
        return np.array([-0.1, 0.0, 0.0]), np.array([0.1, 0.01, 0.0]), a2 + 0.2 * dz, a2
    if case == "point-point":
        a1 = np.array([0.0, 0.0, 0.05])
        a2 = np.array([0.01, 0.0, 0.0])
        return a1 + 0.2 * dz, a1, a2, a2 + 0.2 * unit(np.array([0.2, -0.4, -1.0]))
    raise ValueError(case)


@pytest.mark.parametrize("case", ["line-line", "point-line", "line-point", "point-point"])
def test_segment_to_segment_pair_feature_and_jacobians(two_chains, case):
    c1, c2 = two_chains
    rng = np.random.default_rng(12)
    q1, q2 = qs(c1)[0], qs(c2, seed=1)[0]
    for _ in range(3):
        R, c = random_rotation(rng), rng.uniform(-0.3, 0.3, 3)
        a1, b1, a2, b2 = (c + R @ p for p in canonical_segments(case))
        seg1_of, seg2_of = attach(c1, q1, a1, b1), attach(c2, q2, a2, b2)
        s1, s2 = seg1_of(q1), seg2_of(q2)
        np.testing.assert_allclose(s1.a.t, a1, atol=1e-12)
        np.testing.assert_allclose(s2.b.t, b2, atol=1e-12)
        out = rd.segment_to_segment_pair(s1, s2)
        assert out.feature == case

        def D_of(x, y):
            u, v = seg1_of(x), seg2_of(y)
            return segment_segment_sq(u.a.t, u.b.t, v.a.t, v.b.t)

        assert out.D == pytest.approx(D_of(q1, q2), abs=1e-12)
        assert out.D > 1e-4
        J1, J2 = pair_fd(D_of, q1, q2)
        assert_jacobian(out.J1, J1)
        assert_jacobian(out.J2, J2)


def test_coplanar_shafts_that_do_not_touch_have_a_positive_distance(two_chains):
    c1, c2 = two_chains
    rng = np.random.default_rng(13)
    q1, q2 = qs(c1)[1], qs(c2, seed=1)[1]
    for _ in range(3):
        R, c = random_rotation(rng), rng.uniform(-0.3, 0.3, 3)
        # both in the plane z = 0; the infinite lines meet at (0.2, 0, 0), outside segment 1
        a1, b1 = c + R @ np.array([0.0, 0.0, 0.0]), c + R @ np.array([0.1, 0.0, 0.0])
        a2, b2 = c + R @ np.array([0.2, -0.05, 0.0]), c + R @ np.array([0.2, 0.07, 0.0])
        s1, s2 = attach(c1, q1, a1, b1)(q1), attach(c2, q2, a2, b2)(q2)
        seg = rd.segment_to_segment_pair(s1, s2)
        inf = rd.line_to_line_pair(s1.line, s2.line)
        assert seg.D == pytest.approx(segment_segment_sq(a1, b1, a2, b2), abs=1e-12)
        assert seg.D == pytest.approx(0.1 ** 2, abs=1e-12)
        assert seg.D == pytest.approx(brute_force_segment_sq(a1, b1, a2, b2)[1], abs=1e-9)
        assert inf.D == pytest.approx(0.0, abs=1e-20)
        assert seg.feature == "point-line"


# --- VFI rows and reports ---------------------------------------------------------------------

ETA = 10.0


class Row(NamedTuple):
    """One measured inequality: D, zeta, D_safe, D_safe_dot, sign and J per robot index."""

    D: float
    zeta: float
    D_safe: float
    D_safe_dot: float
    sign: float
    J: dict


def rows(c, kins):
    """A constraint's rows from its readable rows (``reference_rows``) (what the oracle assembles)."""
    D_safe, D_safe_dot = c.D_safe()
    out = []
    for m, _ in reference_measure(c, kins):
        if isinstance(m, rd.PairDistance):
            out.append(Row(m.D, 0.0, D_safe, D_safe_dot, c.sign, {c.robots[0]: m.J1, c.robots[1]: m.J2}))
        else:
            out.append(Row(m.D, m.zeta, D_safe, D_safe_dot, c.sign, {c.robots[0]: m.J}))
    return out


def labels(c, kins):
    return [label for _, label in reference_measure(c, kins)]


def reference_row(zone, J, D, D_safe, zeta, D_safe_dot, eta=ETA):
    """Eqs. (4), (5): restricted -J q_dot <= eta (D - D_safe) + zeta_safe,
    safe J q_dot <= eta (D_safe - D) - zeta_safe, zeta_safe = zeta - D_safe_dot."""
    zeta_safe = zeta - D_safe_dot
    if zone == "restricted":
        return -J, eta * (D - D_safe) + zeta_safe
    return J, eta * (D_safe - D) - zeta_safe


def row_inequality(row, robot, eta=ETA):
    """The inequality a Row stands for: sign J q_dot <= sign (eta (D_safe - D) - zeta_safe)."""
    zeta_safe = row.zeta - row.D_safe_dot
    return row.sign * row.J[robot], row.sign * (eta * (row.D_safe - row.D) - zeta_safe)


def check_row_semantics(row, robot, zone, D_along, q, rng, k=20):
    """For random q_dot, the row holds iff the VFI condition on D_tilde holds, with
    D_dot measured by finite differences of D along q + tau q_dot (and the workspace)."""
    W, w = row_inequality(row, robot)
    W_ref, w_ref = reference_row(zone, row.J[robot], row.D, row.D_safe, row.zeta, row.D_safe_dot)
    np.testing.assert_allclose(W, W_ref, atol=0.0)
    assert w == pytest.approx(w_ref, abs=1e-15)
    checked = 0
    for _ in range(k):
        q_dot = rng.normal(size=len(q))
        D_dot = time_derivative(lambda tau: D_along(q + tau * q_dot, tau))
        Dt_dot_needed = -ETA * (row.D - row.D_safe)  # restricted: d/dt (D - D_safe) >= -eta (D - D_safe)
        if zone == "restricted":
            margin = (D_dot - row.D_safe_dot) - Dt_dot_needed
        else:
            margin = (row.D_safe_dot - D_dot) - ETA * (row.D - row.D_safe)
        if abs(margin) < 1e-5:
            continue
        assert (W @ q_dot <= w) == (margin > 0.0)
        checked += 1
    assert checked >= k // 2


def test_point_to_plane_row_restricted_zone(chain):
    rng = np.random.default_rng(14)
    q = qs(chain)[0]
    k = chain.kinematics(q)
    n = unit(np.array([0.2, -0.3, 1.0]))
    d_pi = float(k.tip.t @ n) - 0.05  # tip 5 cm in front of the plane
    c = PointToPlane("floor", 0, n * 3.0, d_pi, d_safe=0.02)  # the normal is normalised
    c.n_dot = np.array([0.1, 0.2, -0.1])
    c.n_dot = c.n_dot - (c.n_dot @ n) * n  # primitives are read-only: assign a new array
    c.d_pi_dot = 0.3
    (row,) = rows(c, [k])
    assert row.sign == -1.0
    assert row.D == pytest.approx(0.05, abs=1e-14)
    assert row.D_safe == 0.02  # signed plane distance: d_safe as is, not squared
    assert_jacobian(row.J[0], finite_difference(lambda x: float(tip(chain, x).t @ n - d_pi), q))
    assert row.zeta == pytest.approx(float(k.tip.t @ c.n_dot) - 0.3, abs=1e-14)

    def D_along(x, tau):
        nt = unit(n + tau * c.n_dot)
        return float(tip(chain, x).t @ nt - (d_pi + tau * c.d_pi_dot))

    check_row_semantics(row, 0, "restricted", D_along, q, rng)
    rep = c.measure_report([k])
    assert (rep.id, rep.enabled) == ("floor", True)
    assert rep.distance == pytest.approx(0.05, abs=1e-14)
    assert rep.safe_distance == 0.02
    assert rep.violation == 0.0


def test_point_to_plane_report_violation_when_too_close(chain):
    q = qs(chain)[0]
    k = chain.kinematics(q)
    n = np.array([0.0, 0.0, 1.0])
    c = PointToPlane("floor", 0, n, float(k.tip.t[2]) - 0.004, d_safe=0.01)
    rep = c.measure_report([k])
    assert rep.distance == pytest.approx(0.004, abs=1e-14)
    assert rep.violation == pytest.approx(0.006, abs=1e-14)
    # behind the plane: negative signed distance, violation d_safe + depth
    c2 = PointToPlane("floor", 0, n, float(k.tip.t[2]) + 0.003, d_safe=0.01)
    assert c2.measure_report([k]).distance == pytest.approx(-0.003, abs=1e-14)
    assert c2.measure_report([k]).violation == pytest.approx(0.013, abs=1e-14)


def test_line_to_point_entry_sphere_safe_zone_row_and_report(chain):
    rng = np.random.default_rng(15)
    q = qs(chain)[1]
    k = chain.kinematics(q)
    line = k.shaft.line
    # an entry point 3 mm off the shaft line
    off = unit(np.cross(line.l, rng.normal(size=3)))
    p = k.tip.t - 0.05 * line.l + 0.003 * off
    c = LineToPoint("trocar", 0, p, d_safe=0.005)
    assert c.zone == "safe"
    c.p_dot = rng.normal(size=3) * 0.1
    c.d_safe_dot = 0.02
    (row,) = rows(c, [k])
    assert row.sign == 1.0
    assert row.D == pytest.approx(0.003 ** 2, abs=1e-14)
    assert row.D_safe == pytest.approx(0.005 ** 2, abs=1e-16)
    assert row.D_safe_dot == pytest.approx(2 * 0.005 * 0.02, abs=1e-16)

    def D_along(x, tau):
        lx = chain.kinematics(x).shaft.line
        return point_line_sq(p + tau * c.p_dot, lx.l, lx.m)

    assert_jacobian(row.J[0], finite_difference(lambda x: D_along(x, 0.0), q))
    assert row.zeta == pytest.approx(time_derivative(lambda tau: D_along(q, tau)), abs=1e-8)
    check_row_semantics(row, 0, "safe", D_along, q, rng)
    rep = c.measure_report([k])
    assert rep.distance == pytest.approx(0.003, abs=1e-12)  # metres: sqrt of D
    assert rep.safe_distance == 0.005
    assert rep.violation == 0.0
    # the shaft 8 mm from the entry point: outside the 5 mm sphere by 3 mm
    c.p = k.tip.t - 0.05 * line.l + 0.008 * off
    assert c.measure_report([k]).distance == pytest.approx(0.008, abs=1e-12)
    assert c.measure_report([k]).violation == pytest.approx(0.003, abs=1e-12)


def test_point_to_point_sphere_restricted_row(chain):
    rng = np.random.default_rng(16)
    q = qs(chain)[2]
    k = chain.kinematics(q)
    p = k.tip.t + np.array([0.03, 0.0, -0.04])  # 5 cm away
    c = PointToPoint("ball", 0, p, d_safe=0.06)
    c.p_dot = np.array([0.1, -0.2, 0.05])
    (row,) = rows(c, [k])
    assert row.sign == -1.0 and row.D_safe == pytest.approx(0.0036, abs=1e-16)

    def D_along(x, tau):
        return float(np.sum((tip(chain, x).t - p - tau * c.p_dot) ** 2))

    assert_jacobian(row.J[0], finite_difference(lambda x: D_along(x, 0.0), q))
    assert row.zeta == pytest.approx(time_derivative(lambda tau: D_along(q, tau)), abs=1e-8)
    check_row_semantics(row, 0, "restricted", D_along, q, rng)
    rep = c.measure_report([k])
    assert rep.distance == pytest.approx(0.05, abs=1e-12)
    assert rep.violation == pytest.approx(0.01, abs=1e-12)


@pytest.mark.parametrize("indices", [(0, 1), (1, 0)])
def test_tip_to_tip_row_has_jacobians_for_both_robot_indices(two_chains, indices):
    c1, c2 = two_chains
    rng = np.random.default_rng(17)
    q1, q2 = qs(c1)[0], qs(c2, seed=1)[0]
    kins = [c1.kinematics(q1), c2.kinematics(q2)]
    qq = [q1, q2]
    i, j = indices
    c = TipToTip("tips", i, j, d_safe=0.01)
    (row,) = rows(c, kins)
    assert set(row.J) == {0, 1}
    assert row.sign == -1.0 and row.zeta == 0.0 and row.D_safe == pytest.approx(1e-4, abs=1e-18)
    chains = [c1, c2]

    def D_of(x, r):
        t = [tip(chains[s], x if s == r else qq[s]).t for s in (0, 1)]
        return float(np.sum((t[0] - t[1]) ** 2))

    for r in (0, 1):
        assert row.J[r].shape == (chains[r].n,)
        assert_jacobian(row.J[r], finite_difference(lambda x: D_of(x, r), qq[r]))
    d = np.linalg.norm(kins[0].tip.t - kins[1].tip.t)
    rep = c.measure_report(kins)
    assert rep.distance == pytest.approx(d, abs=1e-12)
    assert rep.violation == max(0.01 - d, 0.0)
    # the inequality on the stacked q_dot = [q1_dot, q2_dot] against FD of D along it
    W = -np.concatenate([row.J[0], row.J[1]])
    w = ETA * (row.D - row.D_safe)
    for _ in range(10):
        v1, v2 = rng.normal(size=c1.n), rng.normal(size=c2.n)
        D_dot = time_derivative(lambda tau: float(np.sum((tip(c1, q1 + tau * v1).t - tip(c2, q2 + tau * v2).t) ** 2)))
        assert -W @ np.concatenate([v1, v2]) == pytest.approx(D_dot, abs=1e-6)
        margin = D_dot + ETA * (row.D - row.D_safe)
        if abs(margin) > 1e-5:
            assert (W @ np.concatenate([v1, v2]) <= w) == (margin > 0)


def test_shaft_to_shaft_row_couples_both_robots_and_reports_metres(two_chains):
    c1, c2 = two_chains
    q1, q2 = qs(c1)[0], qs(c2, seed=1)[0]
    k1, k2 = c1.kinematics(q1), c2.kinematics(q2)
    # place robot 2's shaft in the "line-line" geometry relative to robot 1's shaft
    s1 = k1.shaft
    R = np.column_stack([s1.line.l, unit(np.cross(s1.line.l, [0.3, 0.4, 0.5])), np.zeros(3)])
    R[:, 2] = np.cross(R[:, 0], R[:, 1])
    mid = 0.5 * (s1.a.t + s1.b.t)
    a2, b2 = mid + R @ [0.0, -0.1, 0.004], mid + R @ [0.01, 0.1, 0.004]
    seg2_of = attach(c2, q2, a2, b2)
    kins = [k1, SimpleNamespace(tip=k2.tip, shaft=seg2_of(q2))]
    c = ShaftToShaft("shafts", 0, 1, d_safe=0.006)
    (row,) = rows(c, kins)
    assert set(row.J) == {0, 1} and row.sign == -1.0 and row.zeta == 0.0
    assert row.D_safe == pytest.approx(0.006 ** 2, abs=1e-18)
    assert labels(c, kins) == ["line-line"]

    def D_of(x, y):
        u, v = c1.kinematics(x).shaft, seg2_of(y)
        return segment_segment_sq(u.a.t, u.b.t, v.a.t, v.b.t)

    assert row.D == pytest.approx(0.004 ** 2, abs=1e-14)
    J1, J2 = pair_fd(D_of, q1, q2)
    assert_jacobian(row.J[0], J1)
    assert_jacobian(row.J[1], J2)
    rep = c.measure_report(kins)
    assert rep.distance == pytest.approx(0.004, abs=1e-10)
    assert rep.safe_distance == 0.006
    assert rep.violation == pytest.approx(0.002, abs=1e-10)
    assert rep.detail == "line-line"


def test_disabled_constraint_reports_enabled_false(chain):
    q = qs(chain)[0]
    k = chain.kinematics(q)
    c = PointToPoint("off", 0, k.tip.t + np.array([0.0, 0.0, 0.01]), d_safe=0.02, enabled=False)
    rep0 = c.report_of([], [], c.enabled)  # no rows measured
    assert rep0.enabled is False and np.isnan(rep0.distance) and rep0.violation == 0.0
    rep = c.measure_report([k])
    assert rep.enabled is False
    assert rep.distance == pytest.approx(0.01, abs=1e-12)
    assert rep.violation == pytest.approx(0.01, abs=1e-12)


def fixed_tip(t, n=4, rng=None):
    """A tip at t (and a shaft ending there, which the tip's rows do not read)."""
    rng = rng or np.random.default_rng(0)
    tip = Point(np.asarray(t, dtype=float), rng.normal(size=(3, n)))
    return SimpleNamespace(tip=tip, shaft=segment_from_points(Point(tip.t + [0.0, 0.0, 0.1], tip.J_t), tip))


def test_cuboid_tip_at_the_centre_is_half_extents_from_every_wall():
    rng = np.random.default_rng(18)
    R = random_rotation(rng)
    center, half = np.array([0.1, -0.2, 0.3]), np.array([0.05, 0.08, 0.12])
    c = Cuboid("box", 0, center, half, R=R)
    k = fixed_tip(center, rng=rng)
    measured = rows(c, [k])
    assert len(measured) == 6
    np.testing.assert_allclose([r.D for r in measured], np.repeat(half, 2), atol=1e-14)
    assert labels(c, [k]) == [f"wall {f}" for f in ("+x", "-x", "+y", "-y", "+z", "-z")]
    for r in measured:
        assert r.sign == -1.0 and r.D_safe == 0.0 and r.zeta == 0.0
    # each row's Jacobian is its inward normal times J_t: +x wall has normal -R[:, 0]
    normals = np.array([-R[:, 0], R[:, 0], -R[:, 1], R[:, 1], -R[:, 2], R[:, 2]])
    for r, nrm in zip(measured, normals):
        np.testing.assert_allclose(r.J[0], nrm @ k.tip.J_t, atol=1e-14)
    rep = c.measure_report([k])
    assert rep.violation == 0.0
    assert rep.distance == pytest.approx(half.min(), abs=1e-14)


@pytest.mark.parametrize("axis,face", [(0, "+x"), (1, "-y"), (2, "+z")])
def test_cuboid_outside_by_one_millimetre_violates_that_wall(axis, face):
    rng = np.random.default_rng(19)
    R = random_rotation(rng)
    center, half = np.array([0.1, -0.2, 0.3]), np.array([0.05, 0.08, 0.12])
    c = Cuboid("box", 0, center, half, R=R)
    sgn = 1.0 if face[0] == "+" else -1.0
    t = center + sgn * (half[axis] + 1e-3) * R[:, axis]
    kins = [fixed_tip(t, rng=rng)]
    D = {label: r.D for label, r in zip(labels(c, kins), rows(c, kins))}
    assert D[f"wall {face}"] == pytest.approx(-1e-3, abs=1e-14)
    opposite = ("-" if sgn > 0 else "+") + face[1]
    assert D[f"wall {opposite}"] == pytest.approx(2 * half[axis] + 1e-3, abs=1e-14)
    rep = c.measure_report(kins)
    assert rep.detail == f"wall {face}"
    assert rep.violation == pytest.approx(1e-3, abs=1e-14)
    assert rep.distance == pytest.approx(-1e-3, abs=1e-14)


def test_cuboid_rows_match_finite_differences_on_a_chain(chain):
    q = qs(chain)[0]
    k = chain.kinematics(q)
    R = random_rotation(np.random.default_rng(20))
    c = Cuboid("box", 0, k.tip.t + 0.01, np.array([0.1, 0.2, 0.3]), R=R, d_safe=0.005)
    measured = rows(c, [k])

    def D_of(x):
        kk = chain.kinematics(x)
        return np.array([r.D for r in rows(Cuboid("b", 0, k.tip.t + 0.01, np.array([0.1, 0.2, 0.3]), R=R), [kk])])

    J = finite_difference(D_of, q)
    for i, r in enumerate(measured):
        assert_jacobian(r.J[0], J[i])
        assert r.D_safe == 0.005
    # the signed wall distances of a point inside sum to the box size along each axis
    Ds = np.array([r.D for r in measured])
    np.testing.assert_allclose(Ds[0::2] + Ds[1::2], 2 * np.array([0.1, 0.2, 0.3]), atol=1e-14)


@pytest.mark.parametrize("angle", [1e-3, 1e-5, 3e-6, 1e-6, 3e-7, 1e-8])
def test_closest_segment_parameters_of_nearly_parallel_segments(angle):
    # on both sides of PARALLEL_TOLERANCE (sin^2 = 1e-12): the minimum to 1e-9 all the same
    rng = np.random.default_rng(21)
    for _ in range(20):
        a1, d = rng.uniform(-1, 1, 3), unit(rng.normal(size=3))
        perp = unit(np.cross(d, rng.normal(size=3)))
        d2 = (np.cos(angle) * d + np.sin(angle) * perp) * rng.uniform(0.2, 2.0) * rng.choice([-1.0, 1.0])
        a2 = a1 + rng.uniform(-1, 1) * d + rng.uniform(-0.2, 0.2, 3)
        check_closest(a1, a1 + rng.uniform(0.2, 2.0) * d, a2, a2 + d2)


def test_constraints_reject_invalid_parameters():
    with pytest.raises(ValueError, match="d_safe"):
        PointToPoint("p", 0, np.zeros(3), d_safe=-0.01)
    with pytest.raises(ValueError, match="d_safe"):
        PointToPoint("p", 0, np.zeros(3), d_safe=float("nan"))
    with pytest.raises(ValueError, match="zone"):
        LineToPoint("l", 0, np.zeros(3), d_safe=0.01, zone="inside")
    with pytest.raises(ValueError, match="half_extents"):
        Cuboid("c", 0, np.zeros(3), np.array([0.1, 0.0, 0.1]))


def test_squared_constraint_safe_distance_rate_is_twice_d_safe_times_its_rate(chain):
    q = qs(chain)[0]
    k = chain.kinematics(q)
    c = PointToPoint("p", 0, k.tip.t + 0.1, d_safe=0.03)
    c.d_safe_dot = -0.2
    (row,) = rows(c, [k])
    assert row.D_safe == pytest.approx(0.03 ** 2, abs=1e-18)
    assert row.D_safe_dot == pytest.approx(time_derivative(lambda tau: (0.03 + tau * -0.2) ** 2), abs=1e-9)
    pl = PointToPlane("f", 0, np.array([0.0, 0.0, 1.0]), 0.0, d_safe=0.03)
    pl.d_safe_dot = -0.2
    (row,) = rows(pl, [k])
    assert (row.D_safe, row.D_safe_dot) == (0.03, -0.2)
