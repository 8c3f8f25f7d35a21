"""Teleoperation states (dVRK): disabled, aligning, following, clutched; locks and registration
changes of the mapping; the jaw's rate limit. Every transition keeps the desired pose continuous."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.dq import qmul, rotate
from controller.follow import (
    ALIGNING,
    CLUTCHED,
    DISABLED,
    FOLLOWING,
    FollowMachine,
    next_state,
    rate_limited,
    rotation_angle,
)
from controller.teleop import MasterSlaveMapping
from tests.controller.test_teleop import R_REG, engaged_mapping, q_axis

T_M0 = np.array([0.1, 0.2, 0.3])
R_TOOL = q_axis([0, 1, 0], 2.0)  # the tool's orientation
T_TOOL = np.array([0.0, 0.0, -0.1])


def machine(alignment="offset", tolerance=math.radians(5.0)):
    mapping = MasterSlaveMapping(0.5, R_REG)
    mapping.engage(T_M0, q_axis([1, 0, 0], 0.3), T_TOOL, R_TOOL)
    return FollowMachine(mapping, alignment, tolerance), mapping


def aligned_master(mapping, extra=0.0):
    """The master orientation whose registered orientation is the tool's, turned by ``extra`` rad."""
    r = qmul(mapping.r_reg * [1, -1, -1, -1], R_TOOL)
    return qmul(r, q_axis([0, 0, 1], extra))


def test_rotation_angle_ignores_the_quaternion_sign():
    a, b = q_axis([1, 0, 0], 0.2), q_axis([1, 0, 0], 0.5)
    assert rotation_angle(a, b) == pytest.approx(0.3, abs=1e-12)
    assert rotation_angle(a, -b) == pytest.approx(0.3, abs=1e-12)


@pytest.mark.parametrize("state, present, clutch, absolute, aligned, expected", [
    (FOLLOWING, False, False, False, False, DISABLED),
    (FOLLOWING, False, True, True, True, DISABLED),
    (FOLLOWING, True, True, False, False, CLUTCHED),
    (CLUTCHED, True, False, False, False, FOLLOWING),   # offset: release follows at once
    (CLUTCHED, True, False, True, False, ALIGNING),     # absolute: release re-checks the orientation
    (ALIGNING, True, False, True, True, FOLLOWING),
    (FOLLOWING, True, False, True, False, FOLLOWING),   # alignment is checked on entry only
    (DISABLED, True, False, True, False, ALIGNING),
    (DISABLED, True, False, False, False, FOLLOWING),
])
def test_state_transitions_as_on_the_dvrk(state, present, clutch, absolute, aligned, expected):
    assert next_state(state, present, clutch, absolute, aligned) == expected


def test_offset_alignment_engages_at_once_without_a_jump():
    fm, mapping = machine("offset")
    r_m = q_axis([1, 1, 0], 1.0)  # far from the tool's orientation: offset alignment does not care
    assert fm.state == DISABLED and not mapping.holding  # not evaluated yet: the mapping as engaged
    assert fm.update(False, False, T_M0, r_m, R_TOOL) == DISABLED and mapping.holding
    assert fm.update(True, False, T_M0 + 0.01, r_m, R_TOOL) == FOLLOWING
    t_d, r_d = mapping.desired(T_M0 + 0.01, r_m)
    np.testing.assert_allclose(t_d, T_TOOL, atol=1e-15)
    assert rotation_angle(r_d, R_TOOL) < 1e-7


def test_absolute_alignment_waits_within_tolerance_then_follows_without_a_jump():
    fm, mapping = machine("absolute", tolerance=math.radians(5.0))
    held = mapping.desired(T_M0, q_axis([1, 0, 0], 0.3))
    for extra_deg in (40.0, 10.0, 5.5):
        r_m = aligned_master(mapping, math.radians(extra_deg))
        assert fm.update(True, False, T_M0, r_m, R_TOOL) == ALIGNING
        assert fm.alignment_error(r_m, R_TOOL) == pytest.approx(math.radians(extra_deg), abs=1e-9)
        t_d, r_d = mapping.desired(T_M0 + [0.05, 0, 0], r_m)  # the robot does not move while aligning
        np.testing.assert_array_equal(t_d, held[0])
        np.testing.assert_array_equal(r_d, held[1])
    r_m = aligned_master(mapping, math.radians(4.5))
    assert fm.update(True, False, T_M0, r_m, R_TOOL) == FOLLOWING
    t_d, r_d = mapping.desired(T_M0, r_m)
    np.testing.assert_allclose(t_d, held[0], atol=1e-15)
    assert rotation_angle(r_d, held[1]) < 1e-7  # the 4.5 deg residual became the offset
    # following: the master's rotation from here on turns the tool by the same angle
    dr = q_axis([0, 0, 1], 0.3)
    _, r_d2 = mapping.desired(T_M0, qmul(dr, r_m))
    assert rotation_angle(r_d2, r_d) == pytest.approx(0.3, abs=1e-9)


def test_clutch_and_presence_hold_and_resume_without_a_jump():
    fm, mapping = machine("offset")
    r_m = q_axis([1, 0, 0], 0.3)
    fm.update(True, False, T_M0, r_m, R_TOOL)
    path = [T_M0 + [0.002 * k, 0.0, 0.0] for k in range(40)]
    out, k = [], 0
    for present, clutch in [(True, False), (True, True), (True, False), (False, False), (True, False)]:
        for _ in range(8):
            fm.update(present, clutch, path[k], r_m, R_TOOL)
            out.append(mapping.desired(path[k], r_m)[0].copy())
            k += 1
    steps = np.linalg.norm(np.diff(np.array(out), axis=0), axis=1)
    # following moves 0.5 * 2 mm = 1 mm a period; no transition makes a bigger step
    assert steps.max() <= 0.001 + 1e-12
    np.testing.assert_array_equal(out[8], out[15])    # clutched: held
    np.testing.assert_array_equal(out[24], out[31])   # disabled: held


def test_translation_lock_holds_the_translation_and_unlock_does_not_jump():
    m, t_m0, r_m0, t_s0, _ = engaged_mapping(scale=0.5)
    t_a, _ = m.desired(t_m0 + [0.02, 0, 0], r_m0)
    m.set_locks(True, False)
    dr = q_axis([0, 0, 1], 0.2)
    t_b, r_b = m.desired(t_m0 + [0.08, 0.01, 0], qmul(dr, r_m0))
    np.testing.assert_array_equal(t_b, t_a)  # translation held at its value when locked
    assert rotation_angle(r_b, m.desired(t_m0 + [0.02, 0, 0], r_m0)[1]) == pytest.approx(0.2, abs=1e-9)
    m.desired(t_m0 + [0.08, 0.01, 0], qmul(dr, r_m0))  # the rotation follows meanwhile
    m.set_locks(False, False)
    t_c, _ = m.desired(t_m0 + [0.08, 0.01, 0], qmul(dr, r_m0))
    np.testing.assert_allclose(t_c, t_a, atol=1e-15)  # unlocking does not jump
    t_d, _ = m.desired(t_m0 + [0.09, 0.01, 0], qmul(dr, r_m0))
    np.testing.assert_allclose(t_d - t_c, rotate(R_REG, [0.005, 0, 0]), atol=1e-15)


def test_rotation_lock_holds_the_rotation_while_translation_follows():
    m, t_m0, r_m0, t_s0, _ = engaged_mapping(scale=0.5)
    _, r_a = m.desired(t_m0, r_m0)
    m.set_locks(False, True)
    t_b, r_b = m.desired(t_m0 + [0.02, 0, 0], qmul(q_axis([1, 0, 0], 0.7), r_m0))
    np.testing.assert_array_equal(r_b, r_a)
    np.testing.assert_allclose(t_b - t_s0, [0.0, 0.01, 0.0], atol=1e-15)
    m.set_locks(False, False)
    _, r_c = m.desired(t_m0 + [0.02, 0, 0], qmul(q_axis([1, 0, 0], 0.7), r_m0))
    assert rotation_angle(r_c, r_a) < 1e-7


def test_unlocking_the_rotation_in_absolute_alignment_realigns():
    fm, mapping = machine("absolute")
    r_m = aligned_master(mapping)
    assert fm.update(True, False, T_M0, r_m, R_TOOL) == FOLLOWING
    fm.set_locks(False, True)
    r_far = aligned_master(mapping, 0.5)  # the hand turns while the rotation is locked
    mapping.desired(T_M0, r_far)
    fm.set_locks(False, False)
    assert fm.state == ALIGNING and mapping.holding
    assert fm.update(True, False, T_M0, r_far, R_TOOL) == ALIGNING
    assert fm.update(True, False, T_M0, r_m, R_TOOL) == FOLLOWING


def test_a_new_registration_reanchors_without_a_jump():
    m, t_m0, r_m0, t_s0, r_s0 = engaged_mapping(scale=0.5)
    t_a, r_a = m.desired(t_m0 + [0.02, 0, 0], r_m0)
    m.set_registration(q_axis([1, 0, 0], math.pi / 2))  # master y is now slave z
    t_b, r_b = m.desired(t_m0 + [0.02, 0, 0], r_m0)
    np.testing.assert_allclose(t_b, t_a, atol=1e-15)
    assert rotation_angle(r_b, r_a) < 1e-7
    t_c, _ = m.desired(t_m0 + [0.02, 0.01, 0], r_m0)
    np.testing.assert_allclose(t_c - t_b, [0.0, 0.0, 0.005], atol=1e-15)


def test_the_jaw_moves_at_its_rate_and_stops_at_its_target():
    v, out = 0.0, []
    for _ in range(600):
        v = rate_limited(v, 1.0, 2.0 * math.pi, 0.001)
        out.append(v)
    assert max(np.diff(out)) <= 2.0 * math.pi * 0.001 + 1e-15
    assert out[100] == pytest.approx(100 * 0.001 * 2 * math.pi + 0.001 * 2 * math.pi, rel=1e-9)
    assert out[-1] == 1.0


@pytest.mark.parametrize("alignment, tolerance", [("tilted", 0.1), ("absolute", 0.0), ("absolute", 4.0),
                                                  ("offset", math.nan)])
def test_bad_alignment_settings_are_refused(alignment, tolerance):
    with pytest.raises(ValueError, match="alignment"):
        machine(alignment, tolerance)
