"""The dVRK's ROS contract on a real roscore: what dvrk_python's objects open is in the bridge's graph,
topic by topic and type by type, and connects; the latched topics reach a late subscriber; the arm's
services, Jacobian, relative commands and refusals; a teleop pair and the console.

dvrk_python is on no registry: ``dvrk_connections.py`` is this suite's own reading of its code, and
``dvrk_client.py`` (Debian's /usr/bin/python3) opens those connections as its constructors do.
"""

# ruff: noqa: F811 - the fixtures ros and bridge are test_ros1's, imported
from __future__ import annotations

import json
import math
import os
import subprocess
import xmlrpc.client

import httpx
import numpy as np

from tests.app.bridge.dvrk_connections import CONNECTIONS
from tests.app.bridge.test_ros1 import PACKAGES, ROOT, SYSTEM_PYTHON, bridge, ros  # noqa: F401 - fixtures
from tests.polling import until

CLIENT = ROOT / "tests" / "app" / "bridge" / "dvrk_client.py"
SRV = ROOT / "app" / "recording" / "msg" / "crtk_msgs" / "srv"
OBJECTS = [("PSM1", "psm"), ("PSM2", "psm"), ("console", "console"), ("MTML_PSM1", "teleop_psm"),
           ("MTMR_PSM2", "teleop_psm"), ("system", "system")]
"""dvrk_python's objects for the default scene: two PSMs, two MTMs, their pairs, the console, the system."""
PACKAGE = {"OperatingState": "crtk_msgs", "StringStamped": "crtk_msgs", "JointState": "sensor_msgs",
           "Joy": "sensor_msgs", "PoseStamped": "geometry_msgs", "TwistStamped": "geometry_msgs",
           "WrenchStamped": "geometry_msgs", "QuaternionStamped": "geometry_msgs",
           "QueryForwardKinematics": "crtk_msgs", "QueryInverseKinematics": "crtk_msgs"}
STANDARD_MD5 = {"JointState": "3066dcd76a6cfaef579bd0f34173e9fd", "PoseStamped": "d3812c3cbc69362b77dc0b19b345f8f5",
                "String": "992ce8a1687cec8c8bd883ec73ca41d1", "Bool": "8b94c1b53db61fb6aed406028ad6332a",
                "Float64": "fdb28210bfa9d7c91146260178d9a584", "Empty": "d41d8cd98f00b204e9800998ecf8427e"}
"""The MD5 sums of the standard ROS 1 messages (the roslib/genmsg ones every ROS 1 node checks)."""


def dvrk(ros, scenario: str, args: dict, timeout: float = 120) -> dict:
    env = {**os.environ, "ROS_MASTER_URI": ros.uri, "ROS_HOME": str(ros.home), "PYTHONPATH": str(PACKAGES)}
    env.pop("VIRTUAL_ENV", None)
    run = subprocess.run([SYSTEM_PYTHON, str(CLIENT), scenario, json.dumps(args)], env=env, capture_output=True,
                         text=True, timeout=timeout)
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"the client printed nothing:\n{run.stdout}\n{run.stderr}"
    out = json.loads(lines[-1])
    assert "failed" not in out, out["failed"]
    return out


def graph(uri: str):
    """(published, subscribed, services, types) of the ROS graph: topic -> its nodes, and topic -> type."""
    master = xmlrpc.client.ServerProxy(uri)
    pubs, subs, srvs = master.getSystemState("/test")[2]
    return dict(pubs), dict(subs), dict(srvs), dict(master.getTopicTypes("/test")[2])


def ros1_type(short: str) -> str:
    return f"{PACKAGE.get(short, 'std_msgs')}/{short}"


def missing(uri: str) -> list:
    """What dvrk_python's objects open that the bridge's node does not have, with the type the graph has."""
    pubs, subs, srvs, types = graph(uri)
    node = "/vfi_teleop"
    wrong = []
    for ns, what in OBJECTS:
        for topic, short, way in CONNECTIONS[what]:
            name = f"/{ns}/{topic}"
            if way == "srv":
                ok = node in srvs.get(name, [])
            else:  # the bridge is the other side: it publishes what dvrk_python subscribes to
                ok = node in (pubs if way == "sub" else subs).get(name, []) and types.get(name) == ros1_type(short)
            if not ok:
                wrong.append((name, short, way, types.get(name)))
    return wrong


def test_every_connection_of_dvrk_python_is_in_the_bridges_graph_with_its_type(ros, bridge):
    # the constraints publisher comes up last of the publishers; subscriptions and services after it
    try:
        until(lambda: not missing(ros.uri), 60, "the graph")
    except TimeoutError:
        pass
    assert missing(ros.uri) == []


def test_dvrk_python_connects_to_everything_and_the_md5_sums_are_the_standard_ones(ros, bridge):
    out = dvrk(ros, "connect", {"objects": OBJECTS, "srv_folder": str(SRV)})
    assert out["unconnected"] == []  # check_connections passes; rospy connects only equal MD5 sums
    for short, md5 in STANDARD_MD5.items():
        assert out["md5"][short] == md5, short
    for name, md5 in out["genmsg"].items():  # the services' sums as genmsg computes them from the .srv
        assert out["md5"][name] == md5, name


def test_latched_topics_reach_a_late_subscriber(ros, bridge):
    topics = [("/PSM1/operating_state", "OperatingState"), ("/PSM1/tool_type", "String"),
              ("/PSM1/trajectory_j/ratio", "Float64"), ("/console/teleop/scale", "Float64"),
              ("/console/teleop/enabled", "Bool"), ("/MTML_PSM1/current_state", "String"),
              ("/MTML_PSM1/scale", "Float64"), ("/system/volume", "Float64")]
    got = dvrk(ros, "latched", {"topics": topics})["got"]
    assert all(v is not None for v in got.values()), got
    assert got["/PSM1/operating_state"] in ("ENABLED", "DISABLED", "PAUSED")
    assert got["/console/teleop/enabled"] == "True"


def test_the_arm_services_jacobian_relative_commands_and_refusals(ros, bridge):
    out = dvrk(ros, "arm", {"ns": "PSM2"})
    n = len(out["q"])
    # forward_kinematics at the measured joints is measured_cp (the same model, the same q)
    assert out["fk_result"] and math.dist(out["fk"][0], out["measured_cp"][0]) < 1e-6
    assert out["bad_fk"][0] is False and "expected 6" in out["bad_fk"][1]
    # local/: the same pose in the base frame, from the service and from the topic
    assert math.dist(out["local_fk"][0], out["local_measured_cp"][0]) < 1e-6
    assert math.dist(out["local_fk"][0], out["fk"][0]) > 1e-3  # the base is not the world origin
    # the jacobian's translation rows are FK's finite differences
    J = np.array(out["jacobian"]).reshape(out["jacobian_dims"])
    assert J.shape == (6, n)
    assert np.allclose(J[:3], np.array(out["fd_columns"]).T, atol=1e-4)
    # inverse kinematics reaches the pose of q + 0.02 rad; a pose 10 m away is the error reply
    assert out["ik"][1] is True and math.dist(out["ik_check"][0], out["ik_goal"][0]) < 1e-5
    assert out["ik_far"][1] is False and out["ik_far"][0] == [] and "no joint position" in out["ik_far"][2]
    # free, servo_jf, servo_cf: refused on warning, nothing moved
    w = " ".join(out["warnings"])
    assert "free: refused" in w and "servo_jf: refused" in w and "spatial/servo_cf: refused" in w
    assert out["measured_cf"] == [0.0] * 6  # said once on warning when the bridge attached
    assert max(abs(a - b) for a, b in zip(out["after_refusals"], out["q"])) < 1e-6
    # servo_jr moves joint 0 by 0.01 rad from the setpoint; a wrong length is refused; hold stays
    assert abs(out["after_servo_jr"][0] - out["q"][0] - 0.01) < 1e-4
    assert any("servo_jr" in e and "expected 6" in e for e in out["errors"])
    assert max(abs(a - b) for a, b in zip(out["after_hold"], out["after_servo_jr"])) < 1e-4
    assert out["ratio"] == 0.5 and any("set_ratio: ratio: 2.0 is not a ratio" in e for e in out["errors"])
    assert out["measured_cv"][1] == "world"


def test_a_teleop_pair_and_the_console_drive_the_sessions_master(ros, bridge):
    out = dvrk(ros, "teleop", {"pair": "MTML_PSM1"})
    assert out["scale"] == 0.25 and out["console_scale"] == 0.25
    state = httpx.get(f"{bridge['base']}/api/sessions/default/state").json()
    assert [m["motion_scale"] for m in state["masters"]] == [0.25, 0.25]  # set_scale is every master's
    assert out["rotation_locked"] == [1], out["errors"]
    assert out["current_state"] == "DISABLED" and out["following"] is False
    assert out["unselected"] == "MTML_PSM1"

