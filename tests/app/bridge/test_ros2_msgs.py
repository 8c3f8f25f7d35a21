"""The ROS 2 messages of the bridge: type hashes against published values (against rosbags' own
RIHS01 for every type: tests/app/recording/test_msgdef.py), CDR bytes against rosbags' serializer
and our readers against the bytes rosbags writes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from app.bridge import ros2, ros2_msgs
from app.recording import msgdef

OURS = ("crtk_msgs/msg/OperatingState", "crtk_msgs/msg/StringStamped", "vfi_teleop_msgs/msg/ConstraintState",
        "vfi_teleop_msgs/msg/Constraints", "vfi_teleop_msgs/msg/ControllerState")


@pytest.fixture(scope="module")
def store():
    ts = get_typestore(Stores.ROS2_JAZZY)
    for t in OURS:
        pkg, _, name = t.split("/")
        ts.register(get_types_from_msg((msgdef.FOLDER / pkg / "msg" / f"{name}.msg").read_text(), t))
    return ts


def test_type_hashes_are_the_published_ones():
    # as rmw_zenoh (Jazzy) writes them in its key expressions; they appear in many ROS 2 sources
    assert msgdef.type_hash("std_msgs/msg/String") == \
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    assert msgdef.type_hash("geometry_msgs/msg/PoseStamped") == \
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"


def test_key_expression_and_tokens_are_rmw_zenohs():
    h = msgdef.type_hash("geometry_msgs/msg/PoseStamped")
    assert ros2.data_key(3, "/PSM1/measured_cp", "geometry_msgs/msg/PoseStamped", h) == \
        f"3/PSM1/measured_cp/geometry_msgs::msg::dds_::PoseStamped_/{h}"
    assert ros2.mangle("/PSM1/jaw/servo_jp") == "%PSM1%jaw%servo_jp" and ros2.mangle("") == "%"
    a = ros2.attachment(7, 1_700_000_000_123_456_789, bytes(range(16)))
    assert len(a) == 33 and a[:8] == (7).to_bytes(8, "little") and a[16] == 16 and a[17:] == bytes(range(16))


def encoded(store, kind, *values):
    return store.deserialize_cdr(ros2_msgs.ENCODE[kind](*values), ros2_msgs.KINDS[kind])


def test_cdr_out_is_what_rosbags_reads_and_writes(store):
    stamp = 1_700_000_000_250_000_000
    js = encoded(store, "joint_state", stamp, ("a", "bcd"), [0.1, -0.2], [])
    assert list(js.name) == ["a", "bcd"] and js.position.tolist() == [0.1, -0.2] and js.velocity.size == 0
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (1_700_000_000, 250_000_000)
    p = encoded(store, "pose", stamp, "world", [0.01, 0.02, 0.03], [0.5, 0.5, -0.5, 0.5])
    o = p.pose.orientation
    assert p.header.frame_id == "world" and (o.x, o.y, o.z, o.w) == (0.5, -0.5, 0.5, 0.5)
    w = encoded(store, "wrench", stamp, "MTML_base", [1.5, -2.0, 3.25])
    assert (w.wrench.force.x, w.wrench.force.z, w.wrench.torque.y) == (1.5, 3.25, 0.0)
    op = encoded(store, "operating_state", stamp, "ENABLED", True, False)
    assert (op.state, op.is_homed, op.is_busy) == ("ENABLED", True, False)
    cs = encoded(store, "constraints", stamp, [("board", "plane", True, 0.004, 0.001, 0.0),
                                               ("limits", "joint_limits", False, math.nan, 0.0, 0.0)])
    assert [c.id for c in cs.constraints] == ["board", "limits"] and cs.constraints[0].distance == 0.004
    assert math.isnan(cs.constraints[1].distance) and cs.constraints[1].enabled is False
    assert encoded(store, "string", "PSM1: ok").data == "PSM1: ok"
    for kind, values in (("joint_state", (stamp, ("a",), [1.0], [2.0])),
                         ("pose", (stamp, "", [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0])),
                         ("operating_state", (stamp, "FAULT", False, True))):
        ours = ros2_msgs.ENCODE[kind](*values)
        assert store.serialize_cdr(store.deserialize_cdr(ours, ros2_msgs.KINDS[kind]),
                                   ros2_msgs.KINDS[kind]).tobytes() == ours  # byte for byte


def test_cdr_in_reads_what_rosbags_writes(store):
    t = store.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=12, nanosec=500_000_000),
                                      frame_id="world")
    pose = t["geometry_msgs/msg/PoseStamped"](header=header, pose=t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=0.1, y=0.2, z=0.3),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=1.0, w=0.0)))
    got = ros2_msgs.read_pose(store.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped").tobytes())
    assert got == {"frame": "world", "position": [0.1, 0.2, 0.3], "wxyz": [0.0, 0.0, 0.0, 1.0], "stamp": 12.5}
    js = t["sensor_msgs/msg/JointState"](header=header, name=["j1", "j2"], position=np.array([0.5, -0.5]),
                                         velocity=np.array([1.0, 2.0]), effort=np.array([0.25, -0.75]))
    assert ros2_msgs.read_joint_state(store.serialize_cdr(js, "sensor_msgs/msg/JointState").tobytes()) == \
        {"position": [0.5, -0.5], "effort": [0.25, -0.75]}
    joy = t["sensor_msgs/msg/Joy"](header=header, axes=np.array([0.25], np.float32),
                                   buttons=np.array([1, 0], np.int32))
    assert ros2_msgs.read_joy(store.serialize_cdr(joy, "sensor_msgs/msg/Joy").tobytes()) == {"buttons": [1, 0]}
    ss = t["crtk_msgs/msg/StringStamped"](header=header, string="enable")
    assert ros2_msgs.read_string_stamped(store.serialize_cdr(ss, "crtk_msgs/msg/StringStamped").tobytes()) == \
        {"string": "enable"}
    b = t["std_msgs/msg/Bool"](data=True)
    assert ros2_msgs.read_bool(store.serialize_cdr(b, "std_msgs/msg/Bool").tobytes()) == {"data": True}


def test_a_truncated_message_is_a_value_error():
    with pytest.raises(ValueError):
        ros2_msgs.read_pose(ros2_msgs.pose(0, "world", [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0])[:30])
