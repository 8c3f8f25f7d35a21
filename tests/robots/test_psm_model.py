"""dVRK PSM model: FK equals the modified-DH table, RCM, limits, display joints."""

from __future__ import annotations

import math

import numpy as np
import pytest

import robots
from robots import Robot
from robots.models import PSM_URDF

PI = math.pi
# the dVRK PSM's modified-DH table (sawIntuitiveResearchKit), written out again here (independent of the generator):
# alpha, a, d, offset, prismatic?
PSM_DH = [
    (PI / 2, 0.0, 0.0, PI / 2, False),
    (-PI / 2, 0.0, 0.0, -PI / 2, False),
    (PI / 2, 0.0, 0.0, -0.4318, True),
    (0.0, 0.0, 0.4162, 0.0, False),
    (-PI / 2, 0.0, 0.0, -PI / 2, False),
    (-PI / 2, 0.0091, 0.0, -PI / 2, False),
]
TIP = np.array([[0, -1, 0, 0], [0, 0, 1, 0.0102], [-1, 0, 0, 0], [0, 0, 0, 1.0]])


def modified_dh(alpha: float, a: float, theta: float, d: float) -> np.ndarray:
    """Craig: RotX(alpha) TransX(a) RotZ(theta) TransZ(d), as one closed-form matrix."""
    ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    return np.array(
        [
            [ct, -st, 0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0, 0, 0, 1.0],
        ]
    )


def psm_dh_fk(q: np.ndarray) -> list[np.ndarray]:
    """Frames 1..6 of the PSM DH chain at q."""
    T, out = np.eye(4), []
    for (alpha, a, d, offset, prismatic), qi in zip(PSM_DH, q):
        T = T @ (modified_dh(alpha, a, 0.0, d + offset + qi) if prismatic else modified_dh(alpha, a, offset + qi, d))
        out.append(T)
    return out


def rotation_angle(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle (rad) of R1^T R2, accurate for small angles."""
    D = R1.T @ R2
    return float(np.linalg.norm([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]]) / 2)


@pytest.fixture(scope="module")
def psm_with_wrist() -> Robot:
    return Robot.from_urdf(
        PSM_URDF, "tool_tip_link", "outer_roll_link", "z", (-0.2, 0.0),
        display_joints=("jaw",), frames=("outer_wrist_yaw_link",), name="psm_w",
    )


def test_psm_fk_equals_modified_dh_table_at_100_random_configurations(psm_with_wrist, configurations):
    robot = psm_with_wrist
    for q in configurations(robot, 100, seed=1, margin=0.0):
        T6 = psm_dh_fk(q)[-1]
        k = robot.kinematics(q)
        t6, R6, _ = k.frames["outer_wrist_yaw_link"]
        assert np.abs(t6 - T6[:3, 3]).max() <= 1e-9
        assert rotation_angle(R6, T6[:3, :3]) <= 1e-9
        Ttip = T6 @ TIP
        assert np.abs(k.tip.t - Ttip[:3, 3]).max() <= 1e-9
        assert rotation_angle(k.tip_R, Ttip[:3, :3]) <= 1e-9
        assert np.abs(k.tip_R - Ttip[:3, :3]).max() <= 1e-9


def test_psm_every_dh_frame_matches_its_link(psm, configurations):
    names = ["outer_yaw_link", "outer_pitch_link", "outer_insertion_link", "outer_roll_link",
             "outer_wrist_pitch_link", "outer_wrist_yaw_link"]
    for q in configurations(psm, 10, seed=2, margin=0.0):
        for name, T in zip(names, psm_dh_fk(q)):
            t, R = psm.frame_pose(q, name)
            assert np.abs(t - T[:3, 3]).max() <= 1e-9, name
            assert rotation_angle(R, T[:3, :3]) <= 1e-9, name


def test_psm_at_zero_yaw_pitch_shaft_points_down_and_wrist_pitch_is_q3_minus_15_6_mm_beyond_rcm(psm):
    q = np.array([0.0, 0.0, 0.1, 0.7, 0.3, -0.2])
    k = psm.kinematics(q)
    np.testing.assert_allclose(k.shaft.line.l, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(k.shaft.b.t, [0, 0, -(0.1 - 0.0156)], atol=1e-12)
    np.testing.assert_allclose(k.shaft.a.t, [0, 0, -(0.1 - 0.0156) + 0.2], atol=1e-12)
    assert k.shaft.b.t @ k.shaft.line.l > k.shaft.a.t @ k.shaft.line.l  # directed a -> b


def test_psm_shaft_line_passes_through_rcm_for_every_configuration(psm, configurations):
    for q in configurations(psm, 200, seed=3, margin=0.0):
        line = psm.kinematics(q).shaft.line
        assert np.linalg.norm(line.m) <= 1e-9  # moment about the origin = distance * |l|
        assert abs(np.linalg.norm(line.l) - 1.0) <= 1e-12


def test_psm_shaft_line_passes_through_moved_rcm_with_a_base_pose(configurations):
    p = np.array([0.3, -0.2, 0.8])
    wxyz = np.array([0.8, 0.2, -0.4, 0.4])
    robot = robots.psm(name="psm_b", base=(p, wxyz))
    for q in configurations(robot, 100, seed=4, margin=0.0):
        line = robot.kinematics(q).shaft.line
        # moment about the RCM (at p): m - p x l
        assert np.linalg.norm(line.m - np.cross(p, line.l)) <= 1e-9


def test_psm_limits_equal_reference_table_in_si(psm):
    np.testing.assert_array_equal(psm.q_min, [-1.588, -0.925, 0.0, -4.538, -1.396, -1.396])
    np.testing.assert_array_equal(psm.q_max, [1.588, 0.925, 0.24, 4.538, 1.396, 1.396])
    np.testing.assert_array_equal(psm.qd_max, [2.0, 2.0, 0.15, 3.0, 3.0, 3.0])
    assert np.all(psm.q_min < psm.q_home) and np.all(psm.q_home < psm.q_max)


def test_psm_has_six_qp_joints_and_the_jaw_is_display_only(psm):
    assert psm.n == 6
    assert psm.joint_names == ("outer_yaw", "outer_pitch", "outer_insertion", "outer_roll",
                               "outer_wrist_pitch", "outer_wrist_yaw")
    assert "jaw" not in psm.joint_names and psm.display_joints == ("jaw",)
    assert not psm.forceps_mask.any() and psm.forceps_mask.shape == (6,)
    jaw = psm.urdf.joint_map["jaw"].limit
    assert (jaw.lower, jaw.upper) == (-0.698, 1.396)


def test_psm_tool_tip_is_10_2_mm_beyond_the_wrist_yaw_axis_along_the_jaws(psm_with_wrist, configurations):
    for q in configurations(psm_with_wrist, 10, seed=5, margin=0.0):
        k = psm_with_wrist.kinematics(q)
        t6, R6, _ = k.frames["outer_wrist_yaw_link"]
        np.testing.assert_allclose(k.tip.t - t6, 0.0102 * R6[:, 1], atol=1e-12)
        np.testing.assert_allclose(k.tip_R[:, 2], R6[:, 1], atol=1e-12)  # tip z = jaw direction
