"""Finite-difference checks of the primitive Jacobians in controller.primitives.

Each Jacobian is compared with central differences of the primitive itself,
computed from pinocchio's forward kinematics of random serial chains.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.dq import quaternion_from_matrix
from controller.primitives import (
    Point,
    line_from_frame,
    plane_from_frame,
    point_jacobian,
    rotation_jacobian,
    segment_from_points,
    translation_jacobian,
)

from .chain import RandomChain, finite_difference

ATOL = 1e-6
RTOL = 1e-6

CHAINS = [
    (6, 1, None),
    (7, 2, None),
    (7, 3, np.array([0.4, -0.3, 0.2])),
    (8, 4, np.array([-1.0, 0.5, 0.8])),
    (6, 5, np.array([0.0, 0.0, 1.5])),
]


def chain_id(c):
    n, seed, base = c
    return f"n{n}-seed{seed}" + ("-base" if base is not None else "")


@pytest.fixture(params=CHAINS, ids=chain_id)
def chain(request):
    n, seed, base = request.param
    return RandomChain(n, seed, base=base)


def configurations(chain, k=3):
    rng = np.random.default_rng(1000 + chain.n)
    return [chain.random_q(rng) for _ in range(k)]


def assert_jacobian(J, J_fd):
    J = np.asarray(J)
    J_fd = np.asarray(J_fd)
    assert J.shape == J_fd.shape
    assert np.all(np.isfinite(J))
    np.testing.assert_allclose(J, J_fd, rtol=RTOL, atol=ATOL)


def test_random_chain_is_not_trivial(chain):
    # guards the other tests: the Jacobians under test are full of non-zero entries
    for q in configurations(chain):
        _, _, J6 = chain.frame(q)
        assert np.linalg.matrix_rank(J6, tol=1e-6) == 6


def test_translation_jacobian_matches_finite_differences(chain):
    for q in configurations(chain):
        _, _, J6 = chain.frame(q)
        J_t = translation_jacobian(J6)
        assert_jacobian(J_t, finite_difference(lambda x: chain.frame(x)[0], q))


def test_rotation_jacobian_matches_finite_differences_of_the_quaternion(chain):
    for q in configurations(chain):
        _, R, J6 = chain.frame(q)
        r0 = quaternion_from_matrix(R)

        def r_of(x):
            r = quaternion_from_matrix(chain.frame(x)[1])
            # the quaternion of R is defined up to sign: keep the branch continuous with r0
            return r if r @ r0 >= 0.0 else -r

        J_r = rotation_jacobian(r0, J6)
        assert_jacobian(J_r, finite_difference(r_of, q))
        # the unit norm is preserved: <r, r_dot> = 0 for every joint
        np.testing.assert_allclose(r0 @ J_r, 0.0, atol=1e-12)


def test_rotation_jacobian_holds_for_either_sign_of_the_quaternion(chain):
    # -r is the same rotation; its rate is -r_dot and the Jacobian must follow it
    q = configurations(chain)[0]
    _, R, J6 = chain.frame(q)
    r0 = quaternion_from_matrix(R)

    def neg_r_of(x):
        r = quaternion_from_matrix(chain.frame(x)[1])
        return -(r if r @ r0 >= 0.0 else -r)

    assert_jacobian(rotation_jacobian(-r0, J6), finite_difference(neg_r_of, q))


def test_point_jacobian_of_a_point_off_the_frame_origin(chain):
    rng = np.random.default_rng(7)
    for q in configurations(chain):
        offset = rng.uniform(-0.3, 0.3, 3)  # in frame coordinates, rigidly attached
        t, R, J6 = chain.frame(q)
        p = t + R @ offset

        def p_of(x):
            tx, Rx, _ = chain.frame(x)
            return tx + Rx @ offset

        assert np.linalg.norm(p - t) > 1e-3
        assert_jacobian(point_jacobian(t, J6, p), finite_difference(p_of, q))


def test_point_jacobian_at_the_frame_origin_is_the_translation_jacobian(chain):
    q = configurations(chain)[0]
    t, _, J6 = chain.frame(q)
    np.testing.assert_array_equal(point_jacobian(t, J6, t), translation_jacobian(J6))


def random_axis(rng):
    a = rng.normal(size=3)
    return a / np.linalg.norm(a)


def test_line_from_frame_direction_and_moment_jacobians(chain):
    rng = np.random.default_rng(11)
    for q in configurations(chain):
        axis = random_axis(rng)
        t, R, J6 = chain.frame(q)
        line = line_from_frame(t, R, J6, axis)

        def lm_of(x):
            tx, Rx, _ = chain.frame(x)
            l = Rx @ axis
            return np.concatenate([l, np.cross(tx, l)])

        np.testing.assert_allclose(np.linalg.norm(line.l), 1.0, atol=1e-12)
        np.testing.assert_allclose(line.l, R @ axis, atol=1e-12)
        np.testing.assert_allclose(line.m, np.cross(t, R @ axis), atol=1e-12)
        J = finite_difference(lm_of, q)
        assert_jacobian(line.J_l, J[:3])
        assert_jacobian(line.J_m, J[3:])
        # the direction stays unit and the Pluecker condition <l, m> = 0 is kept
        np.testing.assert_allclose(line.l @ line.J_l, 0.0, atol=1e-12)
        np.testing.assert_allclose(line.m @ line.J_l + line.l @ line.J_m, 0.0, atol=1e-12)


def test_shaft_line_of_the_chain_is_the_frame_z_axis(chain):
    q = configurations(chain)[0]
    t, R, _ = chain.frame(q)
    line = chain.shaft_line(q)
    np.testing.assert_allclose(line.l, R[:, 2], atol=1e-12)
    J = finite_difference(lambda x: chain.shaft_line(x).m, q)
    assert_jacobian(line.J_m, J)


def test_plane_from_frame_normal_and_offset_jacobians(chain):
    rng = np.random.default_rng(13)
    for q in configurations(chain):
        axis = random_axis(rng)
        t, R, J6 = chain.frame(q)
        plane = plane_from_frame(t, R, J6, axis)

        def nd_of(x):
            tx, Rx, _ = chain.frame(x)
            n = Rx @ axis
            return np.concatenate([n, [tx @ n]])

        np.testing.assert_allclose(plane.n, R @ axis, atol=1e-12)
        np.testing.assert_allclose(plane.d_pi, t @ (R @ axis), atol=1e-12)
        J = finite_difference(nd_of, q)
        assert_jacobian(plane.J_n, J[:3])
        assert_jacobian(plane.J_dpi, J[3])


def test_segment_from_points_line_through_both_ends_and_its_jacobians(chain):
    rng = np.random.default_rng(17)
    for q in configurations(chain):
        oa = rng.uniform(-0.2, 0.2, 3)
        ob = rng.uniform(-0.2, 0.2, 3)
        t, R, J6 = chain.frame(q)
        pa, pb = t + R @ oa, t + R @ ob
        seg = segment_from_points(Point(pa, point_jacobian(t, J6, pa)), Point(pb, point_jacobian(t, J6, pb)))

        def lm_of(x):
            tx, Rx, _ = chain.frame(x)
            a, b = tx + Rx @ oa, tx + Rx @ ob
            l = (b - a) / np.linalg.norm(b - a)
            return np.concatenate([l, np.cross(a, l)])

        L = np.linalg.norm(pb - pa)
        np.testing.assert_allclose(seg.line.l, (pb - pa) / L, atol=1e-12)
        # the line passes through both ends: the moment from either end is the same
        np.testing.assert_allclose(seg.line.m, np.cross(pa, seg.line.l), atol=1e-12)
        np.testing.assert_allclose(seg.line.m, np.cross(pb, seg.line.l), atol=1e-12)
        np.testing.assert_array_equal(seg.a.t, pa)
        np.testing.assert_array_equal(seg.b.t, pb)
        J = finite_difference(lm_of, q)
        assert_jacobian(seg.line.J_l, J[:3])
        assert_jacobian(seg.line.J_m, J[3:])


def test_segment_of_the_chain_shaft_matches_the_frame_line(chain):
    # the shaft a -> b lies on the tool z axis: same line as line_from_frame(z)
    q = configurations(chain)[0]
    k = chain.kinematics(q)
    line = chain.shaft_line(q)
    for got, want in zip(k.shaft.line, line):
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_segment_with_coincident_ends_is_rejected():
    p = Point(np.ones(3), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="coincide"):
        segment_from_points(p, p)
