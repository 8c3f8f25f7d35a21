"""The compiled forward kinematics of Robot.kinematics equals pinocchio.

Oracle: pinocchio itself. The fallback path (``computeJointJacobians``, two frame
placements, then the tool kernel) must give the same block to 1e-12, and the tip
rows must equal pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian; checked for both
models, a rotated base, and a URDF written here with every joint type the kernel
handles (RX/RY/RZ, PZ, unaligned revolute and prismatic axes, a negative axis).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin

import robots
import robots.tree as robot_module
from controller import layout
from controller.dq import quaternion_from_matrix
from robots import Robot

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
TOL = 1e-12
BASE = ([0.3, -0.2, 0.75], [0.6, -0.2, 0.7, 0.3])  # normalised by set_base

# (name, type, axis, origin xyz, origin rpy, lower, upper)
TREE_JOINTS = [
    ("j1", "revolute", "0 0 1", "0 0 0.1", "0 0 0", -2.9, 2.9),
    ("j2", "revolute", "0 1 0", "0 0 0.2", "0.2 0 0.1", -2.0, 2.0),
    ("j3", "prismatic", "0 0 1", "0.02 0 0.15", "0 0.3 0", -0.05, 0.12),
    ("j4", "revolute", "0.48 0.6 0.64", "0 0.03 0.2", "0.1 -0.2 0.3", -2.5, 2.5),
    ("j5", "prismatic", "0.6 0 -0.8", "0.01 0.02 0.1", "0 0 0.5", -0.04, 0.06),
    ("j6", "revolute", "1 0 0", "0 0 0.12", "0.3 0 0", -1.8, 1.8),
    ("j7", "revolute", "0 -1 0", "0 0.01 0.08", "0 0.4 0", -2.0, 2.0),
    ("j8", "revolute", "0 0 -1", "0 0 0.06", "0 0 -0.2", -3.0, 3.0),
]
"""Eight QP joints: pinocchio builds RZ, RY, PZ, RevoluteUnaligned, PrismaticUnaligned,
RX and two RevoluteUnaligned (the negative axes)."""


def write_tree_urdf(path: Path) -> Path:
    """An 8-DOF arm on a fixed mount, with a tool (fixed shaft and tip links) and a jaw."""
    links = ['<link name="world"/>', '<link name="mount"/>'] + [f'<link name="l{i}"/>' for i in range(1, 9)]
    joints = [('<joint name="mount_joint" type="fixed"><parent link="world"/><child link="mount"/>'
               '<origin xyz="0.1 -0.05 0.02" rpy="0.1 0.2 -0.3"/></joint>')]
    for i, (name, kind, axis, xyz, rpy, lo, hi) in enumerate(TREE_JOINTS, start=1):
        parent = "mount" if i == 1 else f"l{i - 1}"
        joints.append(
            f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
            f'<limit lower="{lo}" upper="{hi}" effort="10" velocity="2"/></joint>'
        )
    links += ['<link name="shaft"/>', '<link name="tip"/>', '<link name="jaw_link"/>']
    joints += [
        ('<joint name="shaft_mount" type="fixed"><parent link="l6"/><child link="shaft"/>'
         '<origin xyz="0.01 0 0.03" rpy="0 0.1 0"/></joint>'),
        ('<joint name="tip_joint" type="fixed"><parent link="l8"/><child link="tip"/>'
         '<origin xyz="0.005 0.01 0.09" rpy="0.3 -0.1 0.2"/></joint>'),
        ('<joint name="jaw" type="revolute"><parent link="l8"/><child link="jaw_link"/>'
         '<axis xyz="1 0 0"/><limit lower="0" upper="0.8" effort="1" velocity="1"/></joint>'),
    ]
    path.write_text('<?xml version="1.0"?>\n<robot name="tree8">\n' + "\n".join(links + joints) + "\n</robot>\n")
    return path


def tree_robot(tmp_path: Path, **kwargs) -> Robot:
    return Robot.from_urdf(write_tree_urdf(tmp_path / "tree8.urdf"), "tip", "shaft", "z", (0.0, 0.15),
                           display_joints=("jaw",), **kwargs)


def configurations(robot: Robot, count: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(robot.q_min, robot.q_max, size=(count, robot.n))


def pinocchio_block(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The fallback path of Robot.kinematics, forced."""
    robot.compiled = False
    try:
        return robot.kinematics(q).block
    finally:
        robot.compiled = True


def assert_equals_pinocchio(robot: Robot, count: int = 50, seed: int = 0) -> None:
    """At count random q: block == pinocchio path; tip rows and poses == pinocchio frames."""
    assert robot.compiled
    model, data = robot.model, robot.data
    tip, shaft = model.getFrameId(robot.tip_frame), model.getFrameId(robot.shaft_frame)
    u = robot.shaft_axis
    s_a = robot.shaft_ends[0]
    for q in configurations(robot, count, seed):
        k = robot.kinematics(q)
        W = k.block
        assert W.shape == (layout.block_size(robot.n),)
        ref = pinocchio_block(robot, q)
        err = np.abs(W - ref).max()
        assert err <= TOL, f"{robot.name}: max |compiled - pinocchio| = {err:.3g} at q = {q.tolist()}"
        # independently of the tool kernel: pinocchio's own frame placements and Jacobians
        pin.computeJointJacobians(model, data, q)
        Mt = pin.updateFramePlacement(model, data, tip)
        Ms = pin.updateFramePlacement(model, data, shaft)
        J6 = pin.getFrameJacobian(model, data, tip, LWA)
        J = W[layout.VALUES:].reshape(layout.ROWS, robot.n)
        np.testing.assert_allclose(J[layout.J_T:layout.J_T + 3], J6[:3], rtol=0, atol=TOL)
        np.testing.assert_allclose(J[layout.J_W:layout.J_W + 3], J6[3:], rtol=0, atol=TOL)
        np.testing.assert_allclose(W[layout.TIP_T:layout.TIP_T + 3], Mt.translation, rtol=0, atol=TOL)
        np.testing.assert_allclose(W[layout.TIP_RMAT:layout.TIP_RMAT + 9], Mt.rotation.reshape(9), rtol=0, atol=TOL)
        np.testing.assert_allclose(W[layout.TIP_R:layout.TIP_R + 4], quaternion_from_matrix(Mt.rotation), rtol=0,
                                   atol=TOL)
        np.testing.assert_allclose(W[layout.SHAFT_A:layout.SHAFT_A + 3], Ms.translation + Ms.rotation @ (u * s_a),
                                   rtol=0, atol=TOL)
        np.testing.assert_allclose(W[layout.SHAFT_L:layout.SHAFT_L + 3], Ms.rotation @ u, rtol=0, atol=TOL)
        # the named fields are views of the block
        assert k.tip.J_t.shape == (3, robot.n) and k.tip_R.shape == (3, 3)
        assert np.shares_memory(k.tip.J_t, W) and np.shares_memory(k.shaft.line.m, W)


def test_tree_urdf_meets_every_joint_type_the_kernel_handles(tmp_path):
    robot = tree_robot(tmp_path)
    kinds = [robot.model.joints[j].shortname() for j in range(1, robot.model.njoints)]
    assert kinds == ["JointModelRZ", "JointModelRY", "JointModelPZ", "JointModelRevoluteUnaligned",
                     "JointModelPrismaticUnaligned", "JointModelRX", "JointModelRevoluteUnaligned",
                     "JointModelRevoluteUnaligned"]
    assert robot.n == 8 and robot.compiled


def test_psm_compiled_block_equals_pinocchio(psm):
    assert_equals_pinocchio(psm, seed=1)


def test_smartarm_compiled_block_equals_pinocchio(smartarm):
    assert_equals_pinocchio(smartarm, seed=2)


def test_rotated_base_compiled_block_equals_pinocchio():
    assert_equals_pinocchio(robots.smartarm(base=BASE), seed=3)
    assert_equals_pinocchio(robots.psm(base=BASE), seed=4)


def test_tree_urdf_with_prismatic_and_unaligned_joints_equals_pinocchio(tmp_path):
    robot = tree_robot(tmp_path)
    assert_equals_pinocchio(robot, seed=5)
    robot.set_base(*BASE)
    assert_equals_pinocchio(robot, seed=6)


def test_compiled_path_follows_set_base(tmp_path):
    for robot in (robots.smartarm(), tree_robot(tmp_path)):
        plain = robots.smartarm() if robot.name == "smartarm" else tree_robot(tmp_path)
        model, data = robot.model, robot.data
        tip = model.getFrameId(robot.tip_frame)
        for i, base in enumerate((BASE, ([-0.5, 0.1, 0.2], [0.0, 0.0, 0.0, 1.0]), ([0, 0, 0], [1, 0, 0, 0]))):
            robot.set_base(*base)
            Rb, p = robot.base_T[:3, :3], robot.base_T[:3, 3]
            for q in configurations(robot, 10, seed=10 + i):
                k = robot.kinematics(q)
                pin.forwardKinematics(model, data, q)
                np.testing.assert_allclose(k.tip.t, pin.updateFramePlacement(model, data, tip).translation,
                                           rtol=0, atol=TOL)
                k0 = plain.kinematics(q)
                np.testing.assert_allclose(k.tip.t, p + Rb @ k0.tip.t, rtol=0, atol=TOL)
                np.testing.assert_allclose(k.tip_R, Rb @ k0.tip_R, rtol=0, atol=TOL)
                np.testing.assert_allclose(k.shaft.b.t, p + Rb @ k0.shaft.b.t, rtol=0, atol=TOL)
                np.testing.assert_allclose(k.J6_tip[:3], Rb @ k0.J6_tip[:3], rtol=0, atol=TOL)


def test_fallback_path_is_used_for_unknown_joint_types_and_agrees(monkeypatch, tmp_path):
    """A model with a joint type the kernel does not know gets the pinocchio path; both
    paths give the same results (and the forced fallback equals pinocchio's frames)."""
    compiled = tree_robot(tmp_path, base=BASE)
    with monkeypatch.context() as patch:
        patch.delitem(robot_module._JOINT_AXES, "JointModelPrismaticUnaligned")
        fallback = tree_robot(tmp_path, base=BASE)
    assert compiled.compiled and not fallback.compiled and fallback._fk is None
    tip = fallback.model.getFrameId(fallback.tip_frame)
    for q in configurations(fallback, 20, seed=7):
        kf, kc = fallback.kinematics(q), compiled.kinematics(q)
        np.testing.assert_allclose(kf.block, kc.block, rtol=0, atol=TOL)
        pin.computeJointJacobians(fallback.model, fallback.data, q)
        J6 = pin.getFrameJacobian(fallback.model, fallback.data, tip, LWA)
        np.testing.assert_allclose(kf.J6_tip, J6, rtol=0, atol=TOL)
        np.testing.assert_allclose(kf.tip.t, pin.updateFramePlacement(fallback.model, fallback.data, tip).translation,
                                   rtol=0, atol=TOL)
    fallback.set_base([0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])  # set_base keeps the fallback working
    assert not fallback.compiled
    compiled.set_base([0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])
    q = configurations(fallback, 1, seed=8)[0]
    np.testing.assert_allclose(fallback.kinematics(q).block, compiled.kinematics(q).block, rtol=0, atol=TOL)


def test_forced_fallback_equals_compiled_on_every_field(smartarm):
    q = configurations(smartarm, 1, seed=9)[0]
    kc = smartarm.kinematics(q)
    smartarm.compiled = False
    try:
        kf = smartarm.kinematics(q)
    finally:
        smartarm.compiled = True
    for a, b in ((kc.tip.t, kf.tip.t), (kc.tip.J_t, kf.tip.J_t), (kc.rotation.r, kf.rotation.r),
                 (kc.rotation.J_r, kf.rotation.J_r), (kc.tip_R, kf.tip_R), (kc.J6_tip, kf.J6_tip),
                 (kc.shaft.a.t, kf.shaft.a.t), (kc.shaft.b.J_t, kf.shaft.b.J_t), (kc.shaft.line.l, kf.shaft.line.l),
                 (kc.shaft.line.J_m, kf.shaft.line.J_m), (kc.q, kf.q)):
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL)


def test_extra_frames_stay_correct_on_the_compiled_path(tmp_path):
    robot = tree_robot(tmp_path, frames=("l4", ("marker", "l7", (0.01, -0.02, 0.03))), base=BASE)
    assert robot.compiled
    model, data = robot.model, robot.data
    for q in configurations(robot, 10, seed=12):
        k = robot.kinematics(q)
        pin.computeJointJacobians(model, data, q)
        for name, fid in robot._extra:
            t, R, J6 = k.frames[name]
            M = pin.updateFramePlacement(model, data, fid)
            np.testing.assert_allclose(t, M.translation, rtol=0, atol=TOL)
            np.testing.assert_allclose(R, M.rotation, rtol=0, atol=TOL)
            np.testing.assert_allclose(J6, pin.getFrameJacobian(model, data, fid, LWA), rtol=0, atol=TOL)


def test_block_is_the_layout_of_the_fields_and_fresh_per_call(psm):
    q1, q2 = configurations(psm, 2, seed=13)
    k1 = psm.kinematics(q1)
    assert layout.pack(k1) is k1.block
    fields = SimpleNamespace(tip=k1.tip, rotation=k1.rotation, shaft=k1.shaft, tip_R=k1.tip_R, J6_tip=k1.J6_tip)
    np.testing.assert_array_equal(layout.pack(fields), k1.block)  # the fields, packed
    saved = k1.block.copy()
    k2 = psm.kinematics(q2)
    assert not np.shares_memory(k1.block, k2.block)
    np.testing.assert_array_equal(k1.block, saved)
    assert k1.block.flags.c_contiguous and k1.block.dtype == np.float64
