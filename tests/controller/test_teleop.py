"""Master side: motion scaling, registration, orientation offset, clutch and eq. (7)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.dq import qmul, rotate
from controller.teleop import CartesianImpedance, MasterSlaveMapping, normalize_quaternion


def q_axis(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


R_REG = q_axis([0, 0, 1], np.pi / 2)  # master x is slave y


def engaged_mapping(scale=0.5):
    m = MasterSlaveMapping(scale, R_REG)
    t_m0, r_m0 = np.array([0.1, 0.2, 0.3]), q_axis([1, 0, 0], 0.3)
    t_s0, r_s0 = np.array([0.0, 0.0, -0.1]), q_axis([0, 1, 0], 2.0)
    m.engage(t_m0, r_m0, t_s0, r_s0)
    return m, t_m0, r_m0, t_s0, r_s0


def test_engage_does_not_move_the_slave():
    m, t_m0, r_m0, t_s0, r_s0 = engaged_mapping()
    t_d, r_d = m.desired(t_m0, r_m0)
    np.testing.assert_allclose(t_d, t_s0, atol=1e-15)
    assert abs(r_d @ r_s0) == pytest.approx(1.0, abs=1e-12)


def test_relative_translation_is_scaled_and_registered():
    m, t_m0, r_m0, t_s0, _ = engaged_mapping(scale=0.5)
    t_d, _ = m.desired(t_m0 + [0.04, 0, 0], r_m0)
    # 40 mm along master x -> 20 mm along slave y (registration: +90 deg about z)
    np.testing.assert_allclose(t_d - t_s0, [0.0, 0.02, 0.0], atol=1e-15)


def test_orientation_follows_master_rotation_in_slave_coordinates():
    m, t_m0, r_m0, _, r_s0 = engaged_mapping()
    dr = q_axis([0, 0, 1], 0.4)  # rotate the master by 0.4 rad about master z (world-fixed)
    _, r_d = m.desired(t_m0, qmul(dr, r_m0))
    # r_d = r_reg dr r_reg* r_s0: the same 0.4 rad, about the registered axis, applied to r_s0
    expected = qmul(qmul(qmul(R_REG, dr), R_REG * [1, -1, -1, -1]), r_s0)
    assert abs(r_d @ expected) == pytest.approx(1.0, abs=1e-12)


def test_clutch_holds_the_slave_and_release_reanchors_without_a_jump():
    m, t_m0, r_m0, t_s0, _ = engaged_mapping(scale=0.5)
    t_a, r_a = m.desired(t_m0 + [0.02, 0, 0], r_m0)
    m.set_clutch(True, t_m0 + [0.02, 0, 0], r_m0)
    # master moves freely while clutched: the desired pose holds
    t_b, r_b = m.desired(t_m0 + [0.2, -0.1, 0.05], q_axis([1, 1, 0], 1.0))
    np.testing.assert_array_equal(t_b, t_a)
    np.testing.assert_array_equal(r_b, r_a)
    m.set_clutch(False, t_m0 + [0.2, -0.1, 0.05], q_axis([1, 1, 0], 1.0))
    t_c, r_c = m.desired(t_m0 + [0.2, -0.1, 0.05], q_axis([1, 1, 0], 1.0))
    np.testing.assert_allclose(t_c, t_a, atol=1e-15)
    assert abs(r_c @ r_a) == pytest.approx(1.0, abs=1e-12)
    # and motion after release is relative to the new anchor
    t_e, _ = m.desired(t_m0 + [0.2, -0.1, 0.05 + 0.01], q_axis([1, 1, 0], 1.0))
    np.testing.assert_allclose(t_e - t_c, [0, 0, 0.005], atol=1e-15)


def test_motion_scale_change_reanchors_without_a_jump():
    m, t_m0, r_m0, _, _ = engaged_mapping(scale=0.5)
    t_a, _ = m.desired(t_m0 + [0.02, 0, 0], r_m0)
    m.set_motion_scale(1 / 3)
    t_b, _ = m.desired(t_m0 + [0.02, 0, 0], r_m0)
    np.testing.assert_allclose(t_b, t_a, atol=1e-15)
    t_c, _ = m.desired(t_m0 + [0.05, 0, 0], r_m0)
    np.testing.assert_allclose(t_c - t_b, [0, 0.01, 0], atol=1e-15)


def test_impedance_force_for_a_known_error_and_motion_scale():
    """The slave held 5 mm short along slave +y, scale 1/2: 10 mm along master x, eta_f = 350 N/m."""
    m, *_ = engaged_mapping(scale=0.5)
    imp = CartesianImpedance(eta_f=350.0, eta_V=10.0)
    t = np.array([0.0, 0.0, 0.0])
    t_d = np.array([0.0, 0.005, 0.0])  # desired is 5 mm further than the slave got
    F = imp.master_force(m, t, t_d, np.zeros(3))
    # pulls the operator back (master -x) with 350 N/m * 10 mm = 3.5 N
    np.testing.assert_allclose(F, [-3.5, 0.0, 0.0], atol=1e-12)
    # viscosity opposes the master's velocity
    F_v = imp.master_force(m, t, t, np.array([0.0, 0.1, 0.0]))
    np.testing.assert_allclose(F_v, [0.0, -1.0, 0.0], atol=1e-12)


def test_to_master_inverts_the_mapping_of_a_relative_translation():
    m, t_m0, r_m0, t_s0, _ = engaged_mapping(scale=1 / 3)
    d_m = np.array([0.01, -0.02, 0.03])
    t_d, _ = m.desired(t_m0 + d_m, r_m0)
    np.testing.assert_allclose(m.to_master(t_d - t_s0), d_m, atol=1e-15)
    np.testing.assert_allclose(rotate(R_REG, [1.0, 0, 0]), [0, 1.0, 0], atol=1e-15)


@pytest.mark.parametrize("bad", [[0, 0, 0, 0], [np.nan, 0, 0, 1], [1, 0, 0], [np.inf, 0, 0, 0]])
def test_bad_quaternions_are_rejected_with_a_clear_error(bad):
    with pytest.raises(ValueError, match="rotation must be 4 finite numbers"):
        normalize_quaternion(np.array(bad, dtype=float))


def test_non_unit_quaternion_is_normalised():
    np.testing.assert_allclose(normalize_quaternion(np.array([2.0, 0, 0, 0])), [1, 0, 0, 0])


@pytest.mark.parametrize("scale", [0.0, -1.0, np.nan])
def test_bad_motion_scale_is_rejected(scale):
    with pytest.raises(ValueError, match="motion_scale"):
        MasterSlaveMapping(scale)
