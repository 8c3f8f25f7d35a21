"""`vfi-teleop crtk ros2 --rmw dds` against a Cyclone DDS participant of the tests' own in the role of a
ROS 2 node (``app/tools/crtk_dds_client.py``: its message types written by hand from the ROS 2 packages'
fields, ROS 2's default QoS). The scenarios are test_ros2.py's (``ros2_client.py``), run on DDS. No ROS 2
installation: what a ROS 2 node on rmw_cyclonedds_cpp would see is checked as the DDS discovery data
below (topic and type names, QoS, USER_DATA).

One bridged server for the module, on a ROS_DOMAIN_ID of its own; the tests run in file order.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

try:
    import cyclonedds.domain  # noqa: F401
except ImportError:
    if os.environ.get("CI"):
        raise
    pytest.skip("the cyclonedds binding is missing (pip install -e '.[test]')", allow_module_level=True)

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant, BuiltinTopicDcpsPublication  # noqa: E402
from cyclonedds.core import Policy  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402

from app.recording import msgdef  # noqa: E402
from app.tools import crtk_dds_client as dds_client  # noqa: E402
from tests.app.bridge import ros2_checks as checks  # noqa: E402
from tests.app.bridge.test_ros2 import free_port, stop  # noqa: E402
from tests.polling import until  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
CLIENT = Path(__file__).with_name("ros2_client.py")
DOMAIN = random.Random().randrange(100, 200)  # a domain of this module's own: other test runs may share the host


@pytest.fixture(scope="module")
def env():
    os.environ["CYCLONEDDS_URI"] = dds_client.LOCALHOST  # this process's participant: as a local ROS 2 node
    yield {**os.environ, "VFI_TEST_RMW": "dds", "PYTHONPATH": str(ROOT)}
    os.environ.pop("CYCLONEDDS_URI", None)


@pytest.fixture(scope="module")
def graph(env):
    """A participant reading DDS discovery: what ``ros2 topic list -v`` reads on rmw_cyclonedds."""
    dp = DomainParticipant(DOMAIN)
    yield {"dp": dp, "publications": BuiltinDataReader(dp, BuiltinTopicDcpsPublication),
           "participants": BuiltinDataReader(dp, BuiltinTopicDcpsParticipant), "seen": {}, "parts": {}}


def publications(graph) -> dict:
    for s in graph["publications"].take(1000):
        if getattr(s, "topic_name", None):
            graph["seen"][s.topic_name] = s
    return graph["seen"]


@pytest.fixture(scope="module")
def bridge(env, graph, tmp_path_factory):
    out = tmp_path_factory.mktemp("bridge") / "out.txt"
    bridge_env = {k: v for k, v in env.items() if k not in ("CYCLONEDDS_URI", "VFI_TEST_RMW")}  # its own default
    with open(out, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "app", "crtk", "ros2", "--rmw", "dds", "--domain", str(DOMAIN),
                                 "--port", str(free_port()), "--rate", "200", "--image-rate", "0", "--recordings-dir",
                                 str(out.parent / "rec")], cwd=ROOT, env={**bridge_env, "VFI_TELEOP_RT_PRIORITY": "0"},
                                stdout=f, stderr=subprocess.STDOUT)
    try:
        until(lambda: "token=" in out.read_text() and "rt/vfi_teleop/constraints" in publications(graph), 240,
              "the bridge did not come up:\n" + (out.read_text() if out.exists() else ""))
        yield {"proc": proc, "out": out}
    finally:
        stop(proc)


def client(env, scenario: str, ns: str, args: dict | None = None, timeout: float = 120) -> dict:
    run = subprocess.run([sys.executable, str(CLIENT), scenario, str(DOMAIN), ns, json.dumps(args or {})],
                         capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env)
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"the client printed nothing:\n{run.stdout}\n{run.stderr}"
    out = json.loads(lines[-1])
    assert "failed" not in out, out
    return out


def _user_data(qos) -> bytes:
    return qos[Policy.Userdata].data if Policy.Userdata in qos else b""


def test_the_topics_are_ros2s_on_dds(bridge, graph):
    """ROS 2's names (rt/ topics, pkg::msg::dds_::Type_), the RIHS01 type hash in USER_DATA, ROS 2's QoS."""
    seen = publications(graph)
    for ns in ("PSM1", "PSM2"):
        pose = seen[f"rt/{ns}/measured_cp"]
        assert pose.type_name == "geometry_msgs::msg::dds_::PoseStamped_"
        assert _user_data(pose.qos) == f"typehash={msgdef.type_hash('geometry_msgs/msg/PoseStamped')};".encode()
        assert pose.qos[Policy.Reliability] == Policy.Reliability.Reliable(max_blocking_time=100_000_000)
        assert pose.qos[Policy.Durability] == Policy.Durability.Volatile
        assert pose.qos[Policy.History] == Policy.History.KeepLast(10)
        state = seen[f"rt/{ns}/operating_state"]
        assert state.type_name == "crtk_msgs::msg::dds_::OperatingState_"
        assert state.qos[Policy.Durability] == Policy.Durability.TransientLocal  # latched: reaches a late joiner
    assert seen["rt/MTML/servo_cf"].type_name == "geometry_msgs::msg::dds_::WrenchStamped_"
    assert seen["rt/vfi_teleop/constraints"].type_name == "vfi_teleop_msgs::msg::dds_::Constraints_"
    bridge_participant = seen["rt/PSM1/measured_cp"].participant_key
    parts = {p.key: p for p in graph["participants"].take(100)}
    assert _user_data(parts[bridge_participant].qos) == b"enclave=/;"


def test_a_late_subscriber_gets_the_latched_operating_state(bridge, env):
    """A transient-local reader made after the bridge last published operating_state still gets it."""
    dp = DomainParticipant(DOMAIN)
    reader = dds_client.DataReader(dp, dds_client.Topic(dp, "rt/PSM1/operating_state", dds_client.OperatingState),
                                   qos=dds_client.ros2_qos(transient_local=True))
    got = until(lambda: reader.take(1), 30, "no operating_state for a late subscriber")
    assert got[0].state in ("ENABLED", "DISABLED") and isinstance(got[0].is_homed, bool)


def test_its_subscriber_reads_measured_cp(bridge, env):
    checks.read(client(env, "read", "PSM1"))


def test_its_servo_cp_moves_the_tool(bridge, env):
    checks.servo(client(env, "servo_cp", "PSM1", checks.SERVO))


def test_a_servo_cp_through_the_board_leaves_the_tool_at_it(bridge, env):
    """Problem (6) holds over DDS too: 10 cm down, the tool stops at the board's safe distance."""
    checks.through_the_board(client(env, "servo_cp", "PSM1", checks.THROUGH_THE_BOARD))


def test_bad_input_is_refused_on_error_and_nothing_moves(bridge, env):
    checks.bad(client(env, "bad", "PSM2"))
    assert bridge["proc"].poll() is None


def test_a_killed_bridge_leaves_the_graph(bridge, graph):
    """SIGKILL: no goodbye is sent; DDS's lease (Cyclone's default, 10 s) ends its participant."""
    key = publications(graph)["rt/PSM1/measured_cp"].participant_key
    stop(bridge["proc"], signal.SIGKILL)
    gone = {}

    def disposed() -> bool:
        for p in graph["participants"].take(100):
            if p.key == key and not p.sample_info.valid_data:
                gone["at"] = time.monotonic()
        return bool(gone)
    until(disposed, 60, "the killed bridge's participant stayed in the graph")
