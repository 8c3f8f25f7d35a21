"""Property tests of the quaternion / dual-quaternion algebra in controller.dq.

Every identity is checked against an independent definition (the Hamilton
product written out by hand, matrix algebra, numpy's cross product) and against
DQ Robotics as an oracle.
"""

from __future__ import annotations

import dqrobotics as dqr
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controller import dq

SETTINGS = settings(max_examples=60, deadline=None)

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3s = arrays(np.float64, 3, elements=finite)
vec4s = arrays(np.float64, 4, elements=finite)
vec8s = arrays(np.float64, 8, elements=finite)
nonzero3 = vec3s.filter(lambda v: np.linalg.norm(v) > 1e-2)
unit4 = vec4s.filter(lambda v: np.linalg.norm(v) > 1e-2).map(lambda v: v / np.linalg.norm(v))


def hamilton(a, b):
    """Hamilton product written out component by component (independent of dq.qmul)."""
    a1, a2, a3, a4 = a
    b1, b2, b3, b4 = b
    return np.array(
        [
            a1 * b1 - a2 * b2 - a3 * b3 - a4 * b4,
            a1 * b2 + a2 * b1 + a3 * b4 - a4 * b3,
            a1 * b3 - a2 * b4 + a3 * b1 + a4 * b2,
            a1 * b4 + a2 * b3 - a3 * b2 + a4 * b1,
        ]
    )


def close(a, b, tol=1e-12, scale=1.0):
    np.testing.assert_allclose(a, b, rtol=0.0, atol=tol * max(1.0, scale))


# --- Hamilton operators and products ------------------------------------------------


@SETTINGS
@given(vec4s, vec4s)
def test_qmul_is_the_hamilton_product(a, b):
    close(dq.qmul(a, b), hamilton(a, b), scale=100)


@SETTINGS
@given(vec4s, vec4s)
def test_hamiplus4_and_haminus4_give_the_product(a, b):
    ab = dq.qmul(a, b)
    close(dq.hamiplus4(a) @ b, ab, scale=100)
    close(dq.haminus4(b) @ a, ab, scale=100)


@SETTINGS
@given(vec8s, vec8s)
def test_hamiplus8_and_haminus8_give_the_dual_product(a, b):
    ab = dq.dqmul(a, b)
    close(dq.hamiplus8(a) @ b, ab, scale=200)
    close(dq.haminus8(b) @ a, ab, scale=200)


@SETTINGS
@given(vec8s, vec8s)
def test_dqmul_expands_primary_and_dual_parts(a, b):
    # (Pa + eps Da)(Pb + eps Db) = Pa Pb + eps (Pa Db + Da Pb), eps^2 = 0
    expected = np.concatenate(
        [hamilton(a[:4], b[:4]), hamilton(a[:4], b[4:]) + hamilton(a[4:], b[:4])]
    )
    close(dq.dqmul(a, b), expected, scale=200)


@SETTINGS
@given(vec4s, vec8s)
def test_conj_matches_conjugation_matrices(h4, h8):
    close(dq.conj(h4), dq.C4 @ h4)
    close(dq.conj(h8), dq.C8 @ h8)
    # h h* is real for a quaternion and equals ||h||^2
    hh = dq.qmul(h4, dq.conj(h4))
    close(hh, [h4 @ h4, 0.0, 0.0, 0.0], scale=100)


@SETTINGS
@given(unit4, unit4)
def test_products_of_unit_quaternions_are_unit(a, b):
    assert abs(np.linalg.norm(dq.qmul(a, b)) - 1.0) < 1e-12


# --- rotations -------------------------------------------------------------------


@SETTINGS
@given(unit4, vec3s)
def test_rotate_equals_matrix_and_sandwich_product(r, v):
    Rv = dq.rotation_matrix(r) @ v
    sandwich = dq.vec3(dq.qmul(dq.qmul(r, dq.vec4(v)), dq.conj(r)))
    close(dq.rotate(r, v), Rv, scale=10)
    close(dq.rotate(r, v), sandwich, scale=10)


@SETTINGS
@given(unit4)
def test_rotation_matrix_is_orthonormal_with_unit_determinant(r):
    R = dq.rotation_matrix(r)
    close(R @ R.T, np.eye(3))
    assert abs(np.linalg.det(R) - 1.0) < 1e-12


@SETTINGS
@given(unit4)
def test_quaternion_from_matrix_inverts_rotation_matrix_up_to_sign(r):
    q = dq.quaternion_from_matrix(dq.rotation_matrix(r))
    assert q[0] >= 0.0
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    # the same rotation is r or -r
    err = min(np.linalg.norm(q - r), np.linalg.norm(q + r))
    assert err < 1e-9
    close(dq.rotation_matrix(q), dq.rotation_matrix(r), tol=1e-12)


def test_quaternion_from_matrix_handles_every_shepperd_branch():
    # trace > 0, and rotations by pi about x, y, z (trace = -1: the three other branches)
    for r in (
        np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0]),
        np.array([0.0, 1.0, 0.0, 0.0]),
        np.array([0.0, 0.0, 1.0, 0.0]),
        np.array([0.0, 0.0, 0.0, 1.0]),
        np.array([0.01, 0.6, 0.0, -0.8]) / np.linalg.norm([0.01, 0.6, 0.0, -0.8]),
    ):
        q = dq.quaternion_from_matrix(dq.rotation_matrix(r))
        assert min(np.linalg.norm(q - r), np.linalg.norm(q + r)) < 1e-12


# --- poses -------------------------------------------------------------------------


@SETTINGS
@given(unit4, vec3s)
def test_pose_round_trips_translation_and_rotation(r, t):
    x = dq.pose(r, t)
    close(dq.translation(x), t, scale=10)
    close(dq.rotation(x), r)


@SETTINGS
@given(unit4, vec3s)
def test_unit_dual_quaternion_pose_times_conjugate_is_one(r, t):
    x = dq.pose(r, t)
    close(dq.dqmul(x, dq.conj(x)), [1, 0, 0, 0, 0, 0, 0, 0], scale=10)


@SETTINGS
@given(unit4, vec3s, unit4, vec3s)
def test_pose_product_composes_rigid_transforms(r1, t1, r2, t2):
    # x1 x2 = pose(r1 r2, t1 + R(r1) t2): the frame composition of rigid motions
    x = dq.dqmul(dq.pose(r1, t1), dq.pose(r2, t2))
    expected = dq.pose(dq.qmul(r1, r2), t1 + dq.rotation_matrix(r1) @ t2)
    close(x, expected, scale=100)


# --- cross products, lines, planes ---------------------------------------------------


@SETTINGS
@given(vec3s, vec3s)
def test_cross_is_the_vector_product(a, b):
    # component formula, and the defining properties: orthogonal to both, |a x b|^2 = |a|^2|b|^2 - <a,b>^2
    expected = np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
    c = dq.cross(a, b)
    close(c, expected, scale=100)
    assert abs(c @ a) < 1e-10 and abs(c @ b) < 1e-10
    close(c @ c, (a @ a) * (b @ b) - (a @ b) ** 2, tol=1e-9, scale=1e4)


@SETTINGS
@given(vec3s, vec3s)
def test_crossmatrix_is_cross_product(v, u):
    close(dq.crossmatrix(v) @ u, np.cross(v, u), scale=100)
    close(dq.crossmatrix(v), -dq.crossmatrix(v).T)


@SETTINGS
@given(nonzero3, vec3s, finite)
def test_line_has_unit_direction_and_moment_independent_of_point(l, p, s):
    lu, m = dq.line(l, p)
    assert abs(np.linalg.norm(lu) - 1.0) < 1e-12
    close(lu, l / np.linalg.norm(l))
    close(m, np.cross(p, lu), scale=10)
    # another point of the same line has the same moment
    _, m2 = dq.line(l, p + s * l)
    close(m2, m, tol=1e-12, scale=1000)
    # Pluecker condition <l, m> = 0
    assert abs(lu @ m) < 1e-11 * max(1.0, np.linalg.norm(p))


@SETTINGS
@given(nonzero3, vec3s, vec3s)
def test_plane_has_unit_normal_and_offset_of_any_point_in_it(n, p, w):
    nu, d = dq.plane(n, p)
    assert abs(np.linalg.norm(nu) - 1.0) < 1e-12
    close(d, p @ n / np.linalg.norm(n), scale=10)
    # a point moved within the plane gives the same d
    w_in = w - (w @ nu) * nu
    _, d2 = dq.plane(n, p + w_in)
    close(d2, d, tol=1e-11, scale=100)


# --- stacked inputs ------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    arrays(np.float64, (5, 4), elements=finite),
    arrays(np.float64, (5, 4), elements=finite),
    arrays(np.float64, (5, 8), elements=finite),
    arrays(np.float64, (5, 8), elements=finite),
    arrays(np.float64, (5, 3), elements=finite),
)
def test_stacked_inputs_equal_per_element_calls(a, b, A, B, v):
    r = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-3)
    r[np.linalg.norm(r, axis=-1) < 0.5] = [1.0, 0.0, 0.0, 0.0]
    l = v + np.array([0.0, 0.0, 1.0])  # any non-zero direction
    l[np.linalg.norm(l, axis=-1) < 1e-2] = [1.0, 0.0, 0.0]
    cases = [
        (dq.qmul, (a, b)),
        (dq.dqmul, (A, B)),
        (dq.hamiplus4, (a,)),
        (dq.haminus4, (a,)),
        (dq.hamiplus8, (A,)),
        (dq.haminus8, (A,)),
        (dq.conj, (a,)),
        (dq.conj, (A,)),
        (dq.crossmatrix, (v,)),
        (dq.cross, (v, l)),
        (dq.vec3, (a,)),
        (dq.vec4, (v,)),
        (dq.vec8, (a, v)),
        (dq.rotate, (r, v)),
        (dq.rotation_matrix, (r,)),
        (dq.pose, (r, v)),
        (dq.translation, (A,)),
        (dq.rotation, (A,)),
        (lambda l_, p_: np.concatenate(dq.line(l_, p_), -1), (l, v)),
        (lambda n_, p_: np.concatenate([dq.plane(n_, p_)[0], np.asarray(dq.plane(n_, p_)[1])[..., None]], -1), (l, v)),
    ]
    for f, args in cases:
        stacked = np.asarray(f(*args))
        per = np.stack([np.asarray(f(*(x[i] for x in args))) for i in range(5)])
        np.testing.assert_array_equal(stacked.shape, per.shape)
        np.testing.assert_allclose(stacked, per, rtol=0.0, atol=1e-12)


# --- DQ Robotics oracle --------------------------------------------------------------


@SETTINGS
@given(vec4s, vec4s, vec8s, vec8s)
def test_hamilton_operators_and_products_match_dqrobotics(a, b, A, B):
    da, db, dA, dB = dqr.DQ(a), dqr.DQ(b), dqr.DQ(A), dqr.DQ(B)
    close(dq.hamiplus4(a), dqr.hamiplus4(da), scale=10)
    close(dq.haminus4(a), dqr.haminus4(da), scale=10)
    close(dq.hamiplus8(A), dqr.hamiplus8(dA), scale=10)
    close(dq.haminus8(A), dqr.haminus8(dA), scale=10)
    close(dq.qmul(a, b), dqr.vec4(da * db), scale=100)
    close(dq.dqmul(A, B), dqr.vec8(dA * dB), scale=200)
    close(dq.conj(a), dqr.vec4(dqr.conj(da)))
    close(dq.conj(A), dqr.vec8(dqr.conj(dA)))
    close(dq.C4, dqr.C4(), tol=0.0)
    close(dq.C8, dqr.C8(), tol=0.0)


@SETTINGS
@given(vec3s, vec3s)
def test_crossmatrix_matches_dqrobotics_crossmatrix4(v, u):
    close(dqr.crossmatrix4(dqr.DQ(dq.vec4(v)))[1:, 1:], dq.crossmatrix(v))
    close(dqr.vec3(dqr.cross(dqr.DQ(dq.vec4(v)), dqr.DQ(dq.vec4(u)))), np.cross(v, u), scale=100)


@SETTINGS
@given(unit4, vec3s)
def test_pose_translation_rotation_match_dqrobotics(r, t):
    dr, dt = dqr.DQ(r), dqr.DQ(dq.vec4(t))
    x_dqr = dr + dqr.E_ * 0.5 * dt * dr
    x = dq.pose(r, t)
    close(x, dqr.vec8(x_dqr), scale=10)
    close(dq.translation(x), dqr.vec3(dqr.translation(x_dqr)), scale=10)
    close(dq.rotation(x), dqr.vec4(dqr.rotation(x_dqr)))
    close(dq.rotate(r, t), dqr.vec3(dr * dt * dqr.conj(dr)), scale=10)
