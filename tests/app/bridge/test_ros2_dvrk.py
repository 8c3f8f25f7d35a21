"""The dVRK's transient-local topics on ROS 2 (rmw_zenoh's wire format): a subscriber that joins late
gets the last sample from the bridge's publication cache, as rmw_zenoh's transient-local subscription
does (an advanced subscriber detecting late publishers queries the advanced publisher's cache); a
plain subscriber joining late gets nothing of a topic published once. The liveliness token says
transient local."""

# ruff: noqa: F811 - the fixtures router, graph and bridge are test_ros2's, imported
from __future__ import annotations

import struct
import threading

import numpy as np
import pytest

from app.bridge import ros2_msgs
from tests.app.bridge.test_ros2 import bridge, graph, router, tokens, zenoh  # noqa: F401 - fixtures

TOOL_TYPE = "0/PSM1/tool_type/std_msgs::msg::dds_::String_/*"


def text(cdr: bytes) -> str:
    """A std_msgs/String's data from its CDR (4-byte encapsulation, uint32 length with the NUL, bytes)."""
    n = struct.unpack_from("<I", cdr, 4)[0]
    return cdr[8:8 + n - 1].decode()


def late(session, key: str, advanced: bool, seconds: float = 5.0) -> list[bytes]:
    """What a subscriber declared now receives on ``key`` within ``seconds``."""
    import zenoh.ext

    got, event = [], threading.Event()

    def on(sample):
        got.append(sample.payload.to_bytes())
        event.set()
    if advanced:
        sub = zenoh.ext.declare_advanced_subscriber(session, key, on,
                                                    history=zenoh.ext.HistoryConfig(detect_late_publishers=True))
    else:
        sub = session.declare_subscriber(key, on)
    event.wait(seconds)
    sub.undeclare()
    return got


def test_a_late_subscriber_gets_the_latched_tool_type_from_the_cache(bridge, graph):
    got = late(graph, TOOL_TYPE, advanced=True)
    assert got and text(got[-1]) == "psm_left", got  # the robot's model name
    assert late(graph, TOOL_TYPE, advanced=False, seconds=2.0) == []  # published once: only the cache has it


def test_the_latched_topics_tokens_say_transient_local(bridge, graph):
    ts = tokens(graph)
    latched = [t for t in ts if "%PSM1%tool_type" in t or "%PSM1%operating_state" in t]
    assert len(latched) == 2 and all(t.endswith("/:1:,1:,:,:,,") for t in latched), latched
    measured = [t for t in ts if "%PSM1%measured_cp/" in t]
    assert measured and measured[0].endswith("/::,10:,:,:,,")


@pytest.fixture(scope="module")
def store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def test_the_contracts_ros2_kinds_are_what_rosbags_reads(store):
    """The kinds added for the contract: CDR out read back by rosbags (an implementation independent of ours)."""
    m = store.deserialize_cdr(ros2_msgs.twist(5_000_000_123, "world", [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]),
                              "geometry_msgs/msg/TwistStamped")
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (5, 123, "world")
    assert [m.twist.linear.x, m.twist.linear.y, m.twist.angular.z] == [1.0, 2.0, 6.0]
    q = store.deserialize_cdr(ros2_msgs.quaternion(7, "MTML_base", [0.5, -0.5, 0.5, 0.5]),
                              "geometry_msgs/msg/QuaternionStamped").quaternion
    assert [q.w, q.x, q.y, q.z] == [0.5, -0.5, 0.5, 0.5]
    assert list(store.deserialize_cdr(ros2_msgs.joy(9, [2]), "sensor_msgs/msg/Joy").buttons) == [2]
    assert store.deserialize_cdr(ros2_msgs.float64(0.25), "std_msgs/msg/Float64").data == 0.25
    assert store.deserialize_cdr(ros2_msgs.boolean(True), "std_msgs/msg/Bool").data is True
    a = store.deserialize_cdr(ros2_msgs.float64_array(2, 3, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
                              "std_msgs/msg/Float64MultiArray")
    assert [(d.label, d.size, d.stride) for d in a.layout.dim] == [("rows", 2, 6), ("columns", 3, 3)]
    assert list(a.data) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]


def test_the_contracts_ros2_readers_read_what_rosbags_writes(store):
    t = store.types
    f = store.serialize_cdr(t["std_msgs/msg/Float64"](data=0.5), "std_msgs/msg/Float64")
    assert ros2_msgs.read_float64(f) == {"data": 0.5}
    s = store.serialize_cdr(t["std_msgs/msg/String"](data="MTML_PSM1"), "std_msgs/msg/String")
    assert ros2_msgs.read_string(s) == {"data": "MTML_PSM1"}
    dim, lay = t["std_msgs/msg/MultiArrayDimension"], t["std_msgs/msg/MultiArrayLayout"]
    beep = t["std_msgs/msg/Float64MultiArray"](layout=lay(dim=[dim(label="values", size=3, stride=1)], data_offset=0),
                                               data=np.array([0.1, 440.0, 1.0]))
    assert ros2_msgs.read_float64_array(store.serialize_cdr(beep, "std_msgs/msg/Float64MultiArray")) == {
        "data": [0.1, 440.0, 1.0]}
    head = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="world")
    v = t["geometry_msgs/msg/Vector3"]
    w = t["geometry_msgs/msg/WrenchStamped"](header=head, wrench=t["geometry_msgs/msg/Wrench"](
        force=v(x=1.0, y=2.0, z=3.0), torque=v(x=4.0, y=5.0, z=6.0)))
    assert ros2_msgs.read_wrench(store.serialize_cdr(w, "geometry_msgs/msg/WrenchStamped")) == {
        "frame": "world", "force": [1.0, 2.0, 3.0], "torque": [4.0, 5.0, 6.0]}


def test_the_contracts_topics_reach_a_ros2_subscriber(bridge, graph, store):
    cv = late(graph, "0/PSM1/measured_cv/geometry_msgs::msg::dds_::TwistStamped_/*", advanced=False)
    assert cv and store.deserialize_cdr(cv[-1], "geometry_msgs/msg/TwistStamped").header.frame_id == "world"
    jac = late(graph, "0/PSM1/spatial/jacobian/std_msgs::msg::dds_::Float64MultiArray_/*", advanced=False)
    a = store.deserialize_cdr(jac[-1], "std_msgs/msg/Float64MultiArray")
    assert [d.size for d in a.layout.dim] == [6, 6] and len(a.data) == 36
    scale = late(graph, "0/MTML_PSM1/scale/std_msgs::msg::dds_::Float64_/*", advanced=True)  # latched
    assert scale and store.deserialize_cdr(scale[-1], "std_msgs/msg/Float64").data > 0.0
