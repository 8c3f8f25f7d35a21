"""The dVRK's transient-local topics on ROS 2 (rmw_zenoh's wire format): a subscriber that joins late
gets the last sample from the bridge's publication cache, as rmw_zenoh's transient-local subscription
does (an advanced subscriber detecting late publishers queries the advanced publisher's cache); a
plain subscriber joining late gets nothing of a topic published once. The liveliness token says
transient local."""

# ruff: noqa: F811 - the fixtures router, graph and bridge are test_ros2's, imported
from __future__ import annotations

import struct
import threading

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
