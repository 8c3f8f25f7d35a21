"""SmartArm-style model: VS050 DH table, forceps, limits, home configuration."""

from __future__ import annotations

import math

import numpy as np

D = math.pi / 180
# the Denso VS050's modified-DH table in mm: alpha, a, d, theta
VS050_DH_MM = [
    (0.0, 0.0, 345.0, 0.0),
    (-math.pi / 2, 0.0, 0.0, -math.pi / 2),
    (0.0, 250.0, 0.0, -math.pi / 2),
    (-math.pi / 2, 10.0, 255.0, 0.0),
    (math.pi / 2, 0.0, 0.0, 0.0),
    (-math.pi / 2, 0.0, 70.0, 0.0),
]


def vs050_flange(q: np.ndarray) -> np.ndarray:
    """Flange pose (m) from the DH table with elementary 4 x 4 products."""

    def rx(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def rz(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def tr(x, z):
        T = np.eye(4)
        T[0, 3], T[2, 3] = x, z
        return T

    T = np.eye(4)
    for (alpha, a, d, theta), qi in zip(VS050_DH_MM, q):
        T = T @ rx(alpha) @ tr(a / 1000, 0) @ rz(theta + qi) @ tr(0, d / 1000)
    return T


def test_vs050_flange_at_zero_is_at_minus_10_0_920_mm(smartarm):
    t, R = smartarm.frame_pose(np.zeros(8), "link6")
    assert np.abs(t - np.array([-0.010, 0.0, 0.920])).max() <= 1e-9
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-12)


def test_vs050_fk_equals_dh_table_at_random_configurations(smartarm, configurations):
    for q in configurations(smartarm, 100, seed=11, margin=0.0):
        T = vs050_flange(q[:6])
        t, R = smartarm.frame_pose(q, "link6")
        assert np.abs(t - T[:3, 3]).max() <= 1e-9
        assert np.abs(R - T[:3, :3]).max() <= 1e-9


def test_forceps_shaft_is_150_mm_on_the_flange_axis_and_wrist_sits_at_its_end(smartarm, configurations):
    for q in configurations(smartarm, 20, seed=12, margin=0.0):
        k = smartarm.kinematics(q)
        T = vs050_flange(q[:6])
        np.testing.assert_allclose(k.shaft.a.t, T[:3, 3] + 0.040 * T[:3, 2], atol=1e-12)
        np.testing.assert_allclose(k.shaft.b.t, T[:3, 3] + 0.190 * T[:3, 2], atol=1e-12)
        np.testing.assert_allclose(k.shaft.line.l, T[:3, 2], atol=1e-12)
        assert abs(np.linalg.norm(k.shaft.b.t - k.shaft.a.t) - 0.150) <= 1e-12
        # tip within the wrist reach: 4 mm + 8 mm beyond the pitch axis
        assert np.linalg.norm(k.tip.t - k.shaft.b.t) <= 0.012 + 1e-12


def test_forceps_with_straight_wrist_has_tip_12_mm_beyond_the_shaft_end(smartarm):
    q = smartarm.q_home.copy()
    q[6:] = 0.0
    k = smartarm.kinematics(q)
    np.testing.assert_allclose(k.tip.t, k.shaft.b.t + 0.012 * k.shaft.line.l, atol=1e-12)


def test_smartarm_limits_equal_vs050_table_in_radians(smartarm):
    deg_min = [-170, -120, -120, -270, -120, -360]
    deg_max = [170, 120, 151, 270, 120, 360]
    np.testing.assert_allclose(smartarm.q_min[:6], np.array(deg_min) * D, rtol=0, atol=1e-15)
    np.testing.assert_allclose(smartarm.q_max[:6], np.array(deg_max) * D, rtol=0, atol=1e-15)
    np.testing.assert_allclose(smartarm.q_min[6:], [-math.pi / 2] * 2, atol=1e-15)
    np.testing.assert_allclose(smartarm.q_max[6:], [math.pi / 2] * 2, atol=1e-15)
    np.testing.assert_array_equal(smartarm.qd_max, [3.0, 3.0, 3.0, 4.0, 4.0, 4.0, 3.0, 3.0])


def test_smartarm_has_eight_qp_joints_last_two_forceps_grasp_display_only(smartarm):
    assert smartarm.n == 8
    assert smartarm.joint_names[6:] == ("forceps_pitch", "forceps_yaw")
    assert smartarm.forceps_mask.tolist() == [False] * 6 + [True, True]
    assert "grasp" not in smartarm.joint_names and smartarm.display_joints == ("grasp",)


def test_smartarm_home_points_forceps_down_into_a_workspace_in_front(smartarm):
    q = smartarm.q_home
    assert np.all(smartarm.q_min < q) and np.all(q < smartarm.q_max)
    k = smartarm.kinematics(q)
    assert 0.35 <= k.tip.t[0] <= 0.45 and abs(k.tip.t[1]) <= 1e-9
    assert 0.10 <= k.tip.t[2] <= 0.20
    down = -k.shaft.line.l[2]
    assert down >= math.cos(math.radians(0.1))  # shaft within 0.1 deg of -z
    np.testing.assert_allclose(k.tip_R[:, 2], [0, 0, -1], atol=1e-4)
    assert k.shaft.a.t[2] > k.shaft.b.t[2] > k.tip.t[2]  # enters from above
