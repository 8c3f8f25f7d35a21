"""URDF features of real robots: continuous joints, mimic joints, fixed joints merged, package://
resources, a tool tip offset. Checked against yourdfpy's forward kinematics (an independent
implementation), pinocchio's path and finite differences, on small URDFs written here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
import yourdfpy

from controller import JointLimits
from robots import Robot, RobotModelError

MESH_URI = "package://toy_description/meshes/link.stl"


def write_toy(folder: Path, mesh_uri: str = MESH_URI) -> Path:
    """base -fixed- mount -j1 (revolute z)- l1 -j2 (continuous y)- l2 -fixed- l2b -j3 (revolute y)- l3
    -j4 (mimics j3: -0.7 q3 + 0.2, about x)- l4 -fixed- tool; a display joint 'jaw' and its mimic."""
    folder.mkdir(parents=True, exist_ok=True)
    urdf = folder / "toy.urdf"
    visual = f'<visual><geometry><mesh filename="{mesh_uri}" scale="0.5 0.5 0.5"/></geometry></visual>'

    def joint(name, kind, parent, child, xyz, rpy="0 0 0", axis="0 0 1", limit=True, extra=""):
        lim = '<limit lower="-1.5" upper="1.5" effort="1" velocity="2.0"/>' if limit else ""
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{lim}{extra}</joint>')

    links = "".join(f'<link name="{n}">{visual if n == "l1" else ""}</link>'
                    for n in ("base", "mount", "l1", "l2", "l2b", "l3", "l4", "tool", "jaw1", "jaw2"))
    joints = [
        joint("mount_joint", "fixed", "base", "mount", "0 0 0.05", "0 0 0.3", limit=False),
        joint("j1", "revolute", "mount", "l1", "0 0 0.1"),
        joint("j2", "continuous", "l1", "l2", "0.02 0 0.2", "0.1 0 0", "0 1 0", limit=False),
        joint("l2_fixed", "fixed", "l2", "l2b", "0 0.01 0.15", "0 0.2 0", limit=False),
        joint("j3", "revolute", "l2b", "l3", "0 0 0.12", axis="0 1 0"),
        joint("j4", "revolute", "l3", "l4", "0 0 0.1", axis="1 0 0",
              extra='<mimic joint="j3" multiplier="-0.7" offset="0.2"/>'),
        joint("tool_joint", "fixed", "l4", "tool", "0 0 0.05", "0.3 0 0", limit=False),
        joint("jaw", "revolute", "tool", "jaw1", "0 0 0.01"),
        joint("jaw_mimic", "revolute", "tool", "jaw2", "0 0 0.01", extra='<mimic joint="jaw" multiplier="-1"/>'),
    ]
    urdf.write_text(f'<?xml version="1.0"?><robot name="toy">{links}{"".join(joints)}</robot>')
    return urdf


def write_package(root: Path) -> None:
    meshes = root / "toy_description" / "meshes"
    meshes.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=(0.02, 0.02, 0.1)).export(meshes / "link.stl")


def toy(folder: Path, **kw) -> Robot:
    args = dict(tip_frame="tool", shaft_frame="l4", shaft_axis="z", shaft_ends=(0.0, 0.05),
                display_joints=("jaw",), package_dirs=(folder / "pkgs",), velocity_limit=3.0,
                tip_offset=(0.0, 0.0, 0.08))
    return Robot.from_urdf(write_toy(folder), **{**args, **kw})


@pytest.fixture
def robot(tmp_path) -> Robot:
    write_package(tmp_path / "pkgs")
    return toy(tmp_path)


def yourdfpy_tip(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The tool tip by yourdfpy (mimic and continuous joints as it reads them) at QP joints q."""
    u = yourdfpy.URDF.load(str(robot.urdf_path), load_meshes=False)
    u.update_cfg(robot.display_cfg(q))
    T = robot.base_T @ u.get_transform("tool", u.base_link)
    return T[:3, :3] @ np.asarray(robot.tip_offset) + T[:3, 3]


def test_qp_joints_are_the_revolute_and_continuous_ones_and_the_mimic_follows(robot):
    assert robot.joint_names == ("j1", "j2", "j3") and robot.n == 3
    assert robot.compiled


def test_continuous_joint_has_no_position_limit_and_its_velocity_limit_comes_from_the_declaration(robot):
    assert robot.q_min[1] == -np.inf and robot.q_max[1] == np.inf
    assert robot.qd_max.tolist() == [2.0, 3.0, 2.0]  # j2 has no <limit>: velocity_limit
    assert robot.q_home.tolist() == [0.0, 0.0, 0.0]
    for q2 in (7.0, -12.5, 100.0):  # many turns: the same pose as q2 mod 2 pi
        q = np.array([0.3, q2, -0.4])
        np.testing.assert_allclose(robot.kinematics(q).tip.t, yourdfpy_tip(robot, q), atol=1e-12)
        np.testing.assert_allclose(robot.kinematics(q).tip.t,
                                   robot.kinematics(np.array([0.3, np.mod(q2, 2 * np.pi), -0.4])).tip.t, atol=1e-9)
    lim = JointLimits(robot.q_min, robot.q_max, robot.qd_max, 10.0)
    lb, ub = lim.bounds(np.array([1.4, 40.0, 0.0]), 1e-3)
    assert np.all(np.isfinite(lb)) and np.all(np.isfinite(ub))
    assert lb[1] == -3.0 and ub[1] == 3.0  # the continuous joint: velocity limits only


def test_tip_follows_mimic_and_fixed_joints_as_yourdfpy_computes_them(robot, configurations):
    robot.set_base([0.1, -0.2, 0.3], [0.5, 0.5, 0.5, 0.5])
    for q in configurations(robot, 10, seed=41):
        np.testing.assert_allclose(robot.kinematics(q).tip.t, yourdfpy_tip(robot, q), atol=1e-12)


def test_mimic_joint_moves_by_its_multiplier_and_offset(robot):
    """The l4 frame turns about x by -0.7 q3 + 0.2 relative to l3."""
    for q3 in (-1.0, 0.0, 0.8):
        q = np.array([0.2, 0.5, q3])
        _, R3 = robot.frame_pose(q, "l3")
        _, R4 = robot.frame_pose(q, "l4")
        a = -0.7 * q3 + 0.2
        Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        np.testing.assert_allclose(R3.T @ R4, Rx, atol=1e-12)


def test_jacobians_with_mimic_and_continuous_joints_equal_finite_differences(robot, configurations,
                                                                              jacobians_match_fd):
    for q in configurations(robot, 8, seed=42):
        jacobians_match_fd(robot, q, tol=1e-6)


def test_compiled_kinematics_equal_pinocchio_with_mimic_and_continuous_joints(robot, configurations):
    for q in configurations(robot, 8, seed=43):
        robot.compiled = True
        fast = robot.kinematics(q).block.copy()
        robot.compiled = False
        slow = robot.kinematics(q).block
        np.testing.assert_allclose(fast, slow, atol=1e-12)
    robot.compiled = True


def test_fixed_joints_are_merged_and_their_links_are_frames(robot):
    # pinocchio joints: universe, j1, j2, j3 and the mimic j4; the fixed links are frames
    assert robot.model.njoints == 5
    for link in ("mount", "l2b", "tool"):
        assert robot.model.existFrame(link)
    q = np.array([0.1, 0.2, 0.3])
    t_l2, R_l2 = robot.frame_pose(q, "l2")
    t_l2b, R_l2b = robot.frame_pose(q, "l2b")
    c, s = np.cos(0.2), np.sin(0.2)
    np.testing.assert_allclose(R_l2.T @ R_l2b, [[c, 0, s], [0, 1, 0], [-s, 0, c]], atol=1e-12)
    np.testing.assert_allclose(R_l2.T @ (t_l2b - t_l2), [0, 0.01, 0.15], atol=1e-12)


def test_tip_offset_is_in_the_tip_frame(robot, configurations):
    for q in configurations(robot, 5, seed=44):
        t, R = robot.frame_pose(q, "tool")
        np.testing.assert_allclose(robot.kinematics(q).tip.t, t + R @ [0.0, 0.0, 0.08], atol=1e-12)


def test_package_uri_resolves_through_package_dirs(robot, tmp_path):
    assert robot.resources == {MESH_URI: tmp_path / "pkgs" / "toy_description" / "meshes" / "link.stl"}


def test_package_uri_resolves_through_ros_package_path(tmp_path, monkeypatch):
    write_package(tmp_path / "ros_ws" / "src")
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"/nonexistent:{tmp_path / 'ros_ws' / 'src'}")
    r = toy(tmp_path, package_dirs=())
    assert r.resources[MESH_URI] == tmp_path / "ros_ws" / "src" / "toy_description" / "meshes" / "link.stl"


def test_a_folder_that_is_the_package_resolves_its_uris(tmp_path):
    write_package(tmp_path / "pkgs")
    r = toy(tmp_path, package_dirs=(tmp_path / "pkgs" / "toy_description",))
    assert r.resources[MESH_URI].is_file()


def test_unresolvable_uri_names_the_uri_and_every_place_searched(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ros"))
    with pytest.raises(RobotModelError) as e:
        toy(tmp_path, package_dirs=(tmp_path / "a", tmp_path / "b"))
    msg = str(e.value)
    assert e.value.key == "package_dirs" and MESH_URI in msg
    for place in ("a", "b", "ros"):
        assert str(tmp_path / place / "toy_description" / "meshes" / "link.stl") in msg


def test_relative_mesh_path_is_relative_to_the_urdf(tmp_path):
    write_toy(tmp_path / "rel", "meshes/m.stl")
    (tmp_path / "rel" / "meshes").mkdir()
    trimesh.creation.box().export(tmp_path / "rel" / "meshes" / "m.stl")
    r2 = Robot.from_urdf(tmp_path / "rel" / "toy.urdf", "tool", "l4", "z", (0.0, 0.05), display_joints=("jaw",),
                         velocity_limit=1.0)
    assert r2.resources == {"meshes/m.stl": tmp_path / "rel" / "meshes" / "m.stl"}


def test_a_tip_without_a_qp_joint_before_it_is_rejected(tmp_path):
    write_package(tmp_path / "pkgs")
    with pytest.raises(RobotModelError) as e:
        toy(tmp_path, tip_frame="mount", shaft_frame="mount")
    assert e.value.key == "tip_frame" and "'mount'" in str(e.value) and "no QP joint" in str(e.value)


def test_independent_problems_are_reported_together(tmp_path):
    write_package(tmp_path / "pkgs")
    with pytest.raises(RobotModelError) as e:
        toy(tmp_path, tip_frame="nowhere", q_home=[0.0, 0.0])
    assert {k for k, _ in e.value.problems} == {"tip_frame", "q_home"}
