"""Every Jacobian Robot.kinematics returns equals finite differences of its own FK,
and equals the controller.primitives formulas applied to pinocchio's frame Jacobians."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import robots
from controller.dq import quaternion_from_matrix
from controller.primitives import Point, line_from_frame, point_jacobian, rotation_jacobian, segment_from_points
from robots import Robot
from robots.models import PSM_URDF, SMARTARM_URDF

BASE = (np.array([0.25, -0.4, 0.9]), np.array([0.7, -0.3, 0.5, 0.4]))


def with_frames(model: str, base=None) -> Robot:
    if model == "psm":
        return Robot.from_urdf(PSM_URDF, "tool_tip_link", "outer_roll_link", "z", (-0.2, 0.0),
                               display_joints=("jaw",), base=base, name="psm_f",
                               frames=("outer_wrist_pitch_link",
                                       ("clevis", "outer_wrist_yaw_link", (0.001, 0.002, -0.003))))
    return Robot.from_urdf(SMARTARM_URDF, "forceps_tip_link", "forceps_base_link", "z", (0.04, 0.19),
                           display_joints=("grasp",), base=base, name="sa_f",
                           frames=("link4", ("holder", "forceps_base_link", (0.0, 0.01, 0.02))))


@pytest.mark.parametrize("model", ["psm", "smartarm"])
@pytest.mark.parametrize("base", [None, BASE], ids=["identity-base", "moved-base"])
def test_all_jacobians_equal_central_differences_of_fk(model, base, configurations, jacobians_match_fd):
    robot = with_frames(model, base)
    for q in configurations(robot, 12, seed=21):
        jacobians_match_fd(robot, q, tol=1e-6)


@pytest.mark.parametrize("factory", [robots.psm, robots.smartarm])
def test_outputs_equal_controller_primitives_on_pinocchio_frame_jacobians(factory, configurations):
    robot = factory(base=BASE)
    model, data = robot.model, robot.data
    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    tip_id = model.getFrameId(robot.tip_frame)
    shaft_id = model.getFrameId(robot.shaft_frame)
    for q in configurations(robot, 20, seed=22, margin=0.0):
        k = robot.kinematics(q)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J6 = pin.getFrameJacobian(model, data, tip_id, LWA)
        M = data.oMf[tip_id]
        np.testing.assert_allclose(k.tip.t, M.translation, atol=1e-13)
        np.testing.assert_allclose(k.tip_R, M.rotation, atol=1e-13)
        np.testing.assert_allclose(k.J6_tip, J6, atol=1e-12)
        np.testing.assert_allclose(k.rotation.r, quaternion_from_matrix(M.rotation), atol=1e-12)
        assert k.rotation.r[0] >= 0.0
        np.testing.assert_allclose(k.rotation.J_r, rotation_jacobian(k.rotation.r, J6), atol=1e-12)
        # shaft: frame Jacobian of the shaft link, end points by point_jacobian
        Js = pin.getFrameJacobian(model, data, shaft_id, LWA)
        Ms = data.oMf[shaft_id]
        axis = np.array([0.0, 0.0, 1.0])  # both models declare shaft_axis "z" with s_a < s_b
        pa = Ms.translation + Ms.rotation @ (axis * robot.shaft_ends[0])
        pb = Ms.translation + Ms.rotation @ (axis * robot.shaft_ends[1])
        a = Point(pa, point_jacobian(Ms.translation, Js, pa))
        b = Point(pb, point_jacobian(Ms.translation, Js, pb))
        seg = segment_from_points(a, b)
        ref_line = line_from_frame(Ms.translation, Ms.rotation, Js, axis)
        for got, want in ((k.shaft.a.t, pa), (k.shaft.b.t, pb), (k.shaft.a.J_t, a.J_t), (k.shaft.b.J_t, b.J_t),
                          (k.shaft.line.l, seg.line.l), (k.shaft.line.m, seg.line.m),
                          (k.shaft.line.J_l, seg.line.J_l), (k.shaft.line.J_m, seg.line.J_m),
                          (k.shaft.line.l, ref_line.l), (k.shaft.line.m, ref_line.m),
                          (k.shaft.line.J_l, ref_line.J_l), (k.shaft.line.J_m, ref_line.J_m)):
            np.testing.assert_allclose(got, want, atol=1e-12)


def test_shaft_rows_have_zero_columns_for_joints_beyond_the_shaft(psm, smartarm, configurations):
    for robot, first_free in ((psm, 4), (smartarm, 6)):
        q = configurations(robot, 1, seed=23)[0]
        s = robot.kinematics(q).shaft
        for J in (s.a.J_t, s.b.J_t, s.line.J_l, s.line.J_m):
            assert J.shape == (3, robot.n)
            assert np.all(J[:, first_free:] == 0.0)


def test_kinematics_outputs_are_fresh_arrays_not_views_of_pinocchio_data(psm):
    q1, q2 = psm.q_home, psm.q_home + 0.1
    k1 = psm.kinematics(q1)
    saved = [np.array(x, copy=True) for x in (k1.q, k1.tip.t, k1.tip_R, k1.J6_tip, k1.rotation.r,
                                              k1.shaft.a.t, k1.shaft.b.t, k1.shaft.line.m, k1.shaft.line.J_m)]
    psm.kinematics(q2)
    for before, after in zip(saved, (k1.q, k1.tip.t, k1.tip_R, k1.J6_tip, k1.rotation.r,
                                     k1.shaft.a.t, k1.shaft.b.t, k1.shaft.line.m, k1.shaft.line.J_m)):
        np.testing.assert_array_equal(before, after)
    q = psm.q_home.copy()
    k = psm.kinematics(q)
    q[:] = 0.0
    np.testing.assert_array_equal(k.q, psm.q_home)


def test_base_pose_moves_every_output_rigidly(configurations):
    p, wxyz = BASE
    plain, moved = robots.smartarm(), robots.smartarm(base=BASE)
    Rb = pin.Quaternion(wxyz[0], *wxyz[1:]).normalized().matrix()
    np.testing.assert_allclose(moved.base_T[:3, :3], Rb, atol=1e-15)
    for q in configurations(plain, 10, seed=24):
        k0, k1 = plain.kinematics(q), moved.kinematics(q)
        np.testing.assert_allclose(k1.tip.t, p + Rb @ k0.tip.t, atol=1e-12)
        np.testing.assert_allclose(k1.tip_R, Rb @ k0.tip_R, atol=1e-12)
        np.testing.assert_allclose(k1.shaft.a.t, p + Rb @ k0.shaft.a.t, atol=1e-12)
        np.testing.assert_allclose(k1.shaft.line.l, Rb @ k0.shaft.line.l, atol=1e-12)
        np.testing.assert_allclose(k1.tip.J_t, Rb @ k0.tip.J_t, atol=1e-12)
    moved.set_base([0, 0, 0], [1, 0, 0, 0])  # back to identity
    q = configurations(plain, 1, seed=25)[0]
    np.testing.assert_allclose(moved.kinematics(q).tip.t, plain.kinematics(q).tip.t, atol=1e-14)
