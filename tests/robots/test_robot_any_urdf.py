"""Any URDF can be declared with Robot.from_urdf: a 7-DOF arm written here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robots import Robot

# (axis, origin xyz, origin rpy, type, lower, upper, velocity)
JOINTS = [
    ("0 0 1", "0 0 0.1", "0 0 0", "revolute", -2.9, 2.9, 2.0),
    ("0 1 0", "0 0 0.3", "0.1 0 0", "revolute", -2.0, 2.0, 2.0),
    ("1 0 0", "0.05 0 0.25", "0 0.2 0", "revolute", -2.5, 2.5, 2.5),
    ("0.6 0 0.8", "0 0.03 0.25", "0 0 0.3", "revolute", -2.0, 2.0, 2.5),
    ("0 0 1", "0 0 0.1", "0 0 0", "prismatic", -0.05, 0.1, 0.2),
    ("0 1 0", "0 0 0.12", "0.3 0 0", "revolute", -1.8, 1.8, 3.0),
    ("0 0 -1", "0 0 0.06", "0 0 0", "revolute", -3.0, 3.0, 3.0),
]


def write_arm_urdf(path: Path, branch: bool = False) -> Path:
    """The 7-DOF arm with a tool; ``branch`` adds a QP joint on a side branch off link 2."""
    links = ['<link name="base"/>'] + [f'<link name="l{i}"><visual><geometry><box size="0.02 0.02 0.1"/></geometry>'
                                       '</visual></link>' for i in range(1, 8)]
    joints = []
    for i, (axis, xyz, rpy, kind, lo, hi, vel) in enumerate(JOINTS, start=1):
        parent = "base" if i == 1 else f"l{i - 1}"
        joints.append(
            f'<joint name="j{i}" type="{kind}"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
            f'<limit lower="{lo}" upper="{hi}" effort="10" velocity="{vel}"/></joint>'
        )
    # tool: a fixed tool link carrying the shaft along its -y axis, a tip, a gripper
    links += ['<link name="tool"/>', '<link name="tip"/>', '<link name="finger"/>', '<link name="finger2"/>']
    joints += [
        '<joint name="tool_mount" type="fixed"><parent link="l7"/><child link="tool"/>'
        '<origin xyz="0 0 0.02" rpy="1.5707963267948966 0 0"/></joint>',
        '<joint name="tip_joint" type="fixed"><parent link="tool"/><child link="tip"/>'
        '<origin xyz="0 -0.21 0" rpy="0 0 0.4"/></joint>',
        '<joint name="gripper" type="revolute"><parent link="tool"/><child link="finger"/>'
        '<axis xyz="0 0 1"/><limit lower="0" upper="0.8" effort="1" velocity="1"/></joint>',
        '<joint name="gripper2" type="revolute"><parent link="tool"/><child link="finger2"/>'
        '<axis xyz="0 0 1"/><limit lower="-0.8" upper="0" effort="1" velocity="1"/>'
        '<mimic joint="gripper" multiplier="-1"/></joint>',
    ]
    if branch:  # a QP joint that does not carry the tool
        links.append('<link name="side"/>')
        joints.insert(2, '<joint name="side_joint" type="revolute"><parent link="l2"/><child link="side"/>'
                         '<origin xyz="0.1 0 0"/><axis xyz="1 0 0"/>'
                         '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
    path.write_text('<?xml version="1.0"?>\n<robot name="arm7">\n' + "\n".join(links + joints) + "\n</robot>\n")
    return path


@pytest.fixture
def arm7(tmp_path) -> Robot:
    return Robot.from_urdf(
        write_arm_urdf(tmp_path / "arm7.urdf"),
        tip_frame="tip", shaft_frame="tool", shaft_axis="-y", shaft_ends=(0.0, 0.2),
        display_joints=("gripper",), frames=("l3", ("elbow_marker", "l4", (0.01, 0.0, 0.05))),
        q_home=[0.1, 0.4, -0.3, 0.5, 0.02, 0.3, -0.2],
    )


def test_seven_dof_urdf_declares_qp_joints_limits_and_display_joints(arm7):
    assert arm7.n == 7 and arm7.name == "arm7"
    assert arm7.joint_names == tuple(f"j{i}" for i in range(1, 8))
    np.testing.assert_array_equal(arm7.q_min, [j[4] for j in JOINTS])
    np.testing.assert_array_equal(arm7.q_max, [j[5] for j in JOINTS])
    np.testing.assert_array_equal(arm7.qd_max, [j[6] for j in JOINTS])
    cfg = arm7.display_cfg(arm7.q_home, {"gripper": 0.5})
    assert cfg == {**dict(zip(arm7.joint_names, arm7.q_home.tolist())), "gripper": 0.5}
    assert set(cfg) == set(arm7.urdf.actuated_joint_names)


def test_seven_dof_urdf_jacobians_equal_finite_differences(arm7, configurations, jacobians_match_fd):
    for q in configurations(arm7, 15, seed=31):
        jacobians_match_fd(arm7, q, tol=1e-6)
    arm7.set_base([0.1, 0.2, -0.3], [0.5, 0.5, -0.5, 0.5])
    for q in configurations(arm7, 5, seed=32):
        jacobians_match_fd(arm7, q, tol=1e-6)


def test_seven_dof_shaft_runs_along_minus_y_of_the_tool_towards_the_tip(arm7, configurations):
    for q in configurations(arm7, 10, seed=33):
        k = arm7.kinematics(q)
        t_tool, R_tool = arm7.frame_pose(q, "tool")
        np.testing.assert_allclose(k.shaft.a.t, t_tool, atol=1e-12)
        np.testing.assert_allclose(k.shaft.b.t, t_tool - 0.2 * R_tool[:, 1], atol=1e-12)
        np.testing.assert_allclose(k.shaft.line.l, -R_tool[:, 1], atol=1e-12)
        np.testing.assert_allclose(k.tip.t, t_tool - 0.21 * R_tool[:, 1], atol=1e-12)


def test_reversed_shaft_ends_keep_the_line_directed_from_a_to_b(tmp_path, configurations):
    robot = Robot.from_urdf(write_arm_urdf(tmp_path / "arm7.urdf"), "tip", "tool", "y", (-0.0, -0.2),
                            display_joints=("gripper",))
    for q in configurations(robot, 5, seed=34):
        s = robot.kinematics(q).shaft
        np.testing.assert_allclose(s.line.l, (s.b.t - s.a.t) / 0.2, atol=1e-12)
        np.testing.assert_allclose(s.line.m, np.cross(s.a.t, s.line.l), atol=1e-12)


def test_a_qp_joint_on_a_side_branch_has_zero_columns_and_fd_still_matches(tmp_path, configurations,
                                                                            jacobians_match_fd):
    robot = Robot.from_urdf(write_arm_urdf(tmp_path / "tree.urdf", branch=True), "tip", "tool", "-y", (0.0, 0.2),
                            display_joints=("gripper",), frames=(("marker", "side", (0.0, 0.05, 0.0)),))
    assert robot.n == 8 and "side_joint" in robot.joint_names
    col = robot.joint_names.index("side_joint")
    for q in configurations(robot, 5, seed=35):
        k = robot.kinematics(q)
        for J in (k.J6_tip, k.rotation.J_r, k.shaft.a.J_t, k.shaft.b.J_t, k.shaft.line.J_l, k.shaft.line.J_m):
            assert np.all(J[:, col] == 0.0)
        assert np.abs(k.frames["marker"][2][:, col]).max() > 0.01  # the branch frame does move
        jacobians_match_fd(robot, q, tol=1e-6)
