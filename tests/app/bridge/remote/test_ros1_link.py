"""The CRTK link (``app.bridge.remote.ros1``) against real middleware: Debian's roscore, and
``vfi-teleop crtk ros1`` in another process playing the dVRK (its PSM1 under ``/PSM1_arm``),
with the fault injector (``faults.Relay``) serving ``/PSM1`` from it in this process.

This module starts rospy's node in the pytest process (one node a process, on this module's
roscore); no other test module does. Tests run in file order and share the arm. Numbers and
orderings of stamps, not speeds: the rate is the bridge's within 25 %, the stale hold is latched
between the bound and the bound + 10 ms after the last message's receive time.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import xmlrpc.client
from contextlib import closing
from pathlib import Path

import pytest

from tests.polling import until

if shutil.which("roscore") is None:
    if os.environ.get("CI"):
        raise RuntimeError("roscore is missing: .ci/run installs ros-core and python3-rospy")
    pytest.skip("ROS 1 is not installed (apt-get install ros-core python3-rospy python3-sensor-msgs)",
                allow_module_level=True)

from app.bridge.remote import faults  # noqa: E402
from app.bridge.remote.gate import STALE_AFTER, ConnectRefused  # noqa: E402
from app.bridge.remote.ros1 import RemoteArm  # noqa: E402
from app.sim.rig import Rig  # noqa: E402
from app.sim.scene import load_scene  # noqa: E402
from tests.app.bridge.remote import link_scenarios as scenarios  # noqa: E402
from tests.app.bridge.test_ros1 import Roscore, free_port, master_pid, topics  # noqa: E402

ROOT = Path(__file__).resolve().parents[4]
RATE = 100.0  # Hz: the arm's --rate (the dVRK's default measured_js rate)
CALM = 0.5  # s: the stale bound of the tests not about staleness (this machine is shared: a 100 Hz stream
# has gaps of more than the default 50 ms under load, which hold the arm for real)
RELAYED = ("measured_js", "operating_state", "jaw/measured_js", "servo_jp", "jaw/servo_jp", "state_command")


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    core = Roscore(tmp_path_factory.mktemp("roshome"))
    core.start()
    os.environ["ROS_MASTER_URI"] = core.uri  # read by rospy when this process's node starts
    yield core
    core.kill()


@pytest.fixture(scope="module")
def arm(ros, tmp_path_factory):
    """``vfi-teleop crtk ros1`` with psm_left as /PSM1_arm, and the relay serving /PSM1."""
    out = tmp_path_factory.mktemp("arm") / "out.txt"
    env = {**os.environ, "ROS_MASTER_URI": ros.uri, "ROS_HOME": str(ros.home), "VFI_TELEOP_RT_PRIORITY": "0",
           "PYTHONPATH": str(ROOT)}
    with open(out, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "app", "crtk", "ros1", "--port", str(free_port()), "--rate",
                                 str(RATE), "--map", "psm_left=PSM1_arm,psm_right=PSM2_arm", "--recordings-dir",
                                 str(out.parent / "rec")], cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT)
    try:
        until(lambda: "/PSM1_arm/measured_js" in topics(ros.uri) and "token=" in out.read_text(), 240,
              "the arm did not come up:\n" + (out.read_text() if out.exists() else ""))
        relay = faults.Relay(arm="PSM1_arm", served="PSM1", topics=RELAYED)
        rig = Rig(load_scene("dvrk_peg_transfer"))
        yield {"proc": proc, "relay": relay, "robot": rig.robots[0], "jaw": rig.jaw_range(0)}
        relay.close()
    finally:
        faults.terminate(proc)


def publishers_of(uri: str, topic: str) -> list[str]:
    pubs = xmlrpc.client.ServerProxy(uri).getSystemState("/test")[2][0]
    return next((nodes for t, nodes in pubs if t == topic), [])


def link(arm, stale_after: float = CALM) -> RemoteArm:
    a = RemoteArm.for_robot("PSM1", arm["robot"], arm["jaw"], stale_after=stale_after)
    a.connect(timeout=10.0)
    return a


def engaged(arm, stale_after: float = CALM) -> RemoteArm:
    a = link(arm, stale_after)
    until(lambda: a.latest() is not None and a.reengage() is None, 10, "the link did not engage")
    return a


def test_a_wrong_joint_count_is_refused_at_connect_before_anything_is_sent(ros, arm):
    r = arm["robot"]
    a = RemoteArm("PSM1", [*r.joint_names, "extra"], [*r.q_min, 0.0], [*r.q_max, 1.0], [*r.qd_max, 1.0])
    expected = len(r.joint_names) + 1
    said = rf"/PSM1/measured_js: {expected - 1} joint positions, expected {expected}"
    with pytest.raises(ConnectRefused, match=said):
        a.connect(timeout=10.0)
    assert a.pub == {}
    assert publishers_of(ros.uri, "/PSM1/servo_jp") == [] and publishers_of(ros.uri, "/PSM1/state_command") == []
    assert arm["relay"].forwarded["servo_jp"] == 0


def test_the_link_reads_every_measured_js_of_psm1_at_the_bridges_rate(ros, arm, record_property):
    """Every sample the relay forwards arrives, and the link's rate is the arm's: 1 / the median
    interval of the stamps, against the same figure from a plain subscriber on /PSM1_arm (the
    arm's rate is --rate in session time; on this shared machine wall time may run faster)."""
    import sensor_msgs.msg as sm

    from app.bridge.remote.ros1 import ros1_node

    stamps: list[float] = []
    plain = ros1_node().Subscriber("/PSM1_arm/measured_js", sm.JointState,
                                   lambda m: stamps.append(m.header.stamp.to_sec()), queue_size=1000)
    a = link(arm)
    try:
        st = scenarios.every_sample_at_the_arms_rate(a, arm["relay"], stamps, RATE, arm["robot"].joint_names,
                                                     record_property)
        assert st["transport"] == "ros1"
    finally:
        a.close()
        plain.unregister()


def test_nothing_is_sent_while_the_arm_is_disabled_and_enabled_again_resumes_only_on_reengage(arm):
    with closing(engaged(arm)) as a:
        scenarios.nothing_while_disabled_and_enabled_resumes_only_on_reengage(a, arm["relay"])


def test_the_jaw_follows_its_servo_jp_and_a_nan_angle_is_not_sent(arm):
    with closing(engaged(arm)) as a:
        scenarios.jaw_follows_and_a_nan_angle_is_not_sent(a, arm["relay"], arm["jaw"])


def test_a_nan_injected_by_the_relay_holds_and_no_command_is_computed_from_it(arm):
    with closing(engaged(arm)) as a:
        scenarios.nan_or_wrong_names_hold_with_the_reason(a, arm["relay"])


def test_a_sigstopped_arm_goes_stale_within_10_ms_of_the_bound(arm, record_property):
    with closing(engaged(arm, STALE_AFTER)) as a:
        scenarios.sigstopped_arm_stale_within_10_ms(a, arm["proc"].pid, faults, record_property)


def test_a_remote_master_sends_the_limited_force_and_stops_as_a_clutch_when_the_operator_goes(ros):
    """A CRTK master played by this process: measured_cp at 200 Hz and operator_present; the
    46 N that eq. (7) asked for in the issue leaves saturated at the MTM's 3 N, on body/servo_cf
    in the base orientation; operator_present released, it ramps to 0 and the master stops."""
    import geometry_msgs.msg as gm
    import sensor_msgs.msg as sm
    import std_msgs.msg as stdm

    from app.bridge.remote.force import DEVICE_CLASSES
    from app.bridge.remote.ros1 import OPERATOR, RemoteMaster, ros1_node

    rospy = ros1_node()
    got, absolute = [], []
    subs = [rospy.Subscriber("/MTML/body/servo_cf", gm.WrenchStamped, got.append, queue_size=1000),
            rospy.Subscriber("/MTML/body/set_cf_orientation_absolute", stdm.Bool, absolute.append)]
    cp = rospy.Publisher("/MTML/measured_cp", gm.PoseStamped, queue_size=10)
    present = rospy.Publisher(OPERATOR, sm.Joy, queue_size=1, latch=True)
    m = RemoteMaster("MTML", device="mtm")
    m.connect()
    pose = gm.PoseStamped(pose=gm.Pose(gm.Point(0.0, 0.0, -0.2), gm.Quaternion(0.0, 0.0, 0.0, 1.0)))

    def stream(seconds, force):
        out = []
        for _ in range(int(seconds * 200)):
            cp.publish(pose)
            time.sleep(0.005)
            out.append((m.driving(), *m.send_force(force, 0.005)))
        return out

    try:
        until(lambda: cp.get_num_connections() > 0 and len(absolute) == 1, 10, "the master did not connect")
        assert absolute[0].data is True
        present.publish(sm.Joy(buttons=[1]))
        until(lambda: m.watch.present, 5, "operator_present did not arrive")
        sent = out = stream(0.5, [0.0, 0.0, 46.0])
        assert out[-1][0] is None and out[-1][2] is True  # driving, saturated
        assert out[-1][1] == pytest.approx((0.0, 0.0, DEVICE_CLASSES["mtm"]))
        time.sleep(0.2)  # the device stream stops: the master stops as a clutch, its force ramps down
        assert "device stream stopped" in m.driving()
        f, _ = m.send_force([0.0, 0.0, 46.0], 0.005)
        assert f[2] == pytest.approx(DEVICE_CLASSES["mtm"] - m.force.rate * 0.005)
        sent = sent + [(m.driving(), f, False)] + stream(0.1, [0.0, 0.0, 46.0])
        present.publish(sm.Joy(buttons=[0]))
        until(lambda: not m.watch.present, 5, "the release did not arrive")
        out = stream(0.3, [0.0, 0.0, 46.0])
        sent = sent + out
        assert all(why == "operator_present released" for why, _, _ in out)
        assert out[-1][1] == (0.0, 0.0, 0.0)
        until(lambda: got and got[-1].wrench.force.z == 0.0, 5, "the zero force did not arrive")
        assert max(w.wrench.force.z for w in got) == pytest.approx(DEVICE_CLASSES["mtm"])
        zs = [f[2] for _, f, _ in sent]
        assert max(abs(a - b) for a, b in zip(zs, zs[1:])) <= m.force.rate * 0.005 * (1 + 1e-9)  # no step
    finally:
        m.close()
        for x in [*subs, cp, present]:
            x.unregister()


def test_the_relay_delays_drops_duplicates_and_reorders_and_the_link_is_not_fooled(arm):
    """What a plain subscriber on /PSM1 sees of each fault, and the link holding nothing for
    duplicates and reordered samples (they are not newer: ignored)."""
    import sensor_msgs.msg as sm

    from app.bridge.remote.ros1 import ros1_node

    seen: list[tuple[float, float]] = []  # (stamp, wall time received), both ROS time (wall clock)
    plain = ros1_node().Subscriber("/PSM1/measured_js", sm.JointState,
                                   lambda m: seen.append((m.header.stamp.to_sec(), time.time())), queue_size=1000)
    with closing(engaged(arm)) as a:
        scenarios.faults_seen_as_such_and_the_link_not_fooled(a, arm["relay"], seen)
        plain.unregister()


def test_a_fault_the_relay_cannot_make_is_refused_naming_what_it_can(arm):
    scenarios.a_fault_the_relay_cannot_make_is_refused(arm["relay"])


def test_a_killed_arm_holds_the_link_and_a_killed_roscore_changes_nothing_more(ros, arm):
    a = engaged(arm)
    try:
        faults.kill(arm["proc"].pid)
        arm["proc"].wait(10)
        until(lambda: a.gate.held is not None and "stale" in a.gate.held, 5, "the link did not hold")
        assert "stale" in a.servo_jp(a.latest().position, 0.01)
        faults.kill_master(ros.uri)
        until(lambda: master_pid(ros.uri) is None, 10, "the master did not die")
        assert "stale" in a.servo_jp(a.latest().position, 0.01) and a.reengage() is not None
    finally:
        a.close()
