"""Bad robot declarations raise RobotModelError naming the file, frame or joint."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import robots
from robots import Robot, RobotModelError
from robots.models import PSM_URDF

PSM_ARGS = dict(tip_frame="tool_tip_link", shaft_frame="outer_roll_link", shaft_axis="z", shaft_ends=(-0.2, 0.0),
                display_joints=("jaw",))


def psm_from(path=PSM_URDF, **kw) -> Robot:
    return Robot.from_urdf(path, **{**PSM_ARGS, **kw})


def test_a_model_error_is_caught_where_a_value_error_is(tmp_path):
    """Callers that catch ValueError (scene loading) get the model's own message, naming the file."""
    missing = tmp_path / "gone.urdf"
    try:
        psm_from(missing)
    except ValueError as exc:
        caught = exc
    assert isinstance(caught, RobotModelError) and str(missing) in str(caught)


def test_missing_urdf_file_names_the_path(tmp_path):
    missing = tmp_path / "nope.urdf"
    with pytest.raises(RobotModelError, match=re.escape(str(missing))) as e:
        psm_from(missing)
    assert "not found" in str(e.value)


def test_malformed_xml_names_the_file_and_the_xml_error(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="x"><link name="a"></robot>')
    with pytest.raises(RobotModelError, match=re.escape(str(bad))) as e:
        psm_from(bad)
    assert "XML error" in str(e.value) and "line 1" in str(e.value)


def test_non_robot_root_is_rejected(tmp_path):
    bad = tmp_path / "notrobot.urdf"
    bad.write_text("<model/>")
    with pytest.raises(RobotModelError, match=r"root element is <model>, expected <robot>"):
        psm_from(bad)


def test_unknown_tip_frame_lists_available_frames():
    with pytest.raises(RobotModelError) as e:
        psm_from(tip_frame="tool_tipp")
    msg = str(e.value)
    assert "'tool_tipp'" in msg and "tip frame" in msg and str(PSM_URDF) in msg
    assert "tool_tip_link" in msg and "outer_roll_link" in msg  # the available frames


def test_unknown_shaft_frame_lists_available_frames():
    with pytest.raises(RobotModelError) as e:
        psm_from(shaft_frame="shaft")
    assert "unknown shaft frame 'shaft'" in str(e.value) and "outer_wrist_pitch_link" in str(e.value)


def test_home_outside_limits_names_joint_value_and_limits():
    q = [0.0, 0.0, 0.3, 0.0, 0.0, 0.0]
    with pytest.raises(RobotModelError) as e:
        psm_from(q_home=q)
    assert "'outer_insertion' = 0.3" in str(e.value) and "[0, 0.24]" in str(e.value)


def test_home_of_wrong_length_gives_expected_length_and_joint_names():
    with pytest.raises(RobotModelError) as e:
        psm_from(q_home=[0.0] * 7)
    msg = str(e.value)
    assert "has 7 values; expected 6" in msg and "'outer_yaw'" in msg and "'outer_wrist_yaw'" in msg


def test_nan_home_is_outside_limits():
    with pytest.raises(RobotModelError, match="'outer_yaw' = nan"):
        psm_from(q_home=[np.nan, 0, 0.1, 0, 0, 0])


def test_unknown_display_joint_lists_movable_joints():
    with pytest.raises(RobotModelError) as e:
        psm_from(display_joints=("gripper",))
    assert "'gripper'" in str(e.value) and "'jaw'" in str(e.value)


def test_unknown_forceps_joint_lists_qp_joints():
    with pytest.raises(RobotModelError, match=r"forceps joints \['jaw'\] are not QP joints"):
        psm_from(forceps_joints=("jaw",))


def test_shaft_axis_and_ends_are_checked():
    with pytest.raises(RobotModelError, match="shaft_axis 'w'"):
        psm_from(shaft_axis="w")
    with pytest.raises(RobotModelError, match="non-zero finite 3-vector"):
        psm_from(shaft_axis=(0, 0, 0))
    with pytest.raises(RobotModelError, match="two finite offsets"):
        psm_from(shaft_ends=(0.1, 0.1))


def test_shaft_end_b_must_be_on_the_tip_side():
    with pytest.raises(RobotModelError, match="second end must be the tool-tip side"):
        psm_from(shaft_ends=(0.0, -0.2))


def test_shaft_on_a_link_not_carrying_the_tip_is_rejected():
    with pytest.raises(RobotModelError, match="not on the kinematic chain of tip frame"):
        psm_from(shaft_frame="jaw_1_link", tip_frame="outer_roll_link")


def test_a_joint_without_a_velocity_limit_needs_one_from_the_declaration(tmp_path):
    p = tmp_path / "cont.urdf"
    p.write_text(
        '<robot name="c"><link name="a"/><link name="b"/>'
        '<joint name="spin" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint></robot>'
    )
    with pytest.raises(RobotModelError) as e:
        Robot.from_urdf(p, "b", "b", "z", (0.0, 0.1))
    assert "'spin'" in str(e.value) and "velocity_limit" in str(e.value) and e.value.key == "velocity_limit"
    assert Robot.from_urdf(p, "b", "b", "z", (-0.1, 0.0), velocity_limit=1.5).qd_max.tolist() == [1.5]


def test_a_floating_joint_in_the_qp_is_rejected_with_advice(tmp_path):
    p = tmp_path / "float.urdf"
    p.write_text(
        '<robot name="c"><link name="a"/><link name="b"/>'
        '<joint name="free" type="floating"><parent link="a"/><child link="b"/></joint></robot>'
    )
    with pytest.raises(RobotModelError) as e:
        Robot.from_urdf(p, "b", "b", "z", (0.0, 0.1))
    assert "'free'" in str(e.value) and "floating" in str(e.value) and "display_joints" in str(e.value)


def test_extra_frame_with_unknown_parent_is_named():
    with pytest.raises(RobotModelError, match="extra frame 'marker'.*'nowhere'"):
        psm_from(frames=(("marker", "nowhere", (0, 0, 0)),))


def test_kinematics_rejects_q_of_wrong_length_naming_the_joints(psm):
    with pytest.raises(ValueError, match=r"expected \(6,\) in order \['outer_yaw'"):
        psm.kinematics(np.zeros(7))


def test_bad_base_pose_is_rejected(psm):
    with pytest.raises(RobotModelError, match="zero norm"):
        robots.psm(base=([0, 0, 0], [0, 0, 0, 0]))
    with pytest.raises(RobotModelError, match="position"):
        psm.set_base([0, 0], [1, 0, 0, 0])


def test_display_cfg_rejects_unknown_extra_joints(psm):
    with pytest.raises(ValueError, match=r"unknown display joints \['grasp'\].*\['jaw'\]"):
        psm.display_cfg(psm.q_home, {"grasp": 0.2})


def test_models_registry_builds_both_models():
    assert set(robots.MODELS) == {"psm", "smartarm"}
    r = robots.MODELS["smartarm"](name="left", base=([0.1, 0, 0], [1, 0, 0, 0]))
    assert r.name == "left" and isinstance(r, Robot)
    np.testing.assert_allclose(r.base_position, [0.1, 0, 0])
    assert Path(robots.MODELS["psm"]().urdf_path).name == "psm.urdf"
