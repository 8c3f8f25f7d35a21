"""The CRTK link on ROS 2 (``app.bridge.remote.ros2``) against real middleware: a zenoh router of the
test's own (``app.bridge.zenohd``, killed for real), ``vfi-teleop crtk ros2`` in another process
playing the dVRK (its PSM1 under ``/PSM1_arm``), and the fault injector (``faults.Ros2Relay``)
serving ``/PSM1`` from it in this process. A master's force is read by zenoh-ros2-sdk (``ros2_listen.py``,
a process of its own), an implementation of rmw_zenoh's format independent of ours.

Tests run in file order and share the arm. Numbers and orderings of stamps, not speeds: the rate
is the bridge's within 25 %, the stale hold is latched between the bound and the bound + 10 ms
after the last message's receive time.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time
from contextlib import closing
from pathlib import Path

import pytest

from tests.polling import until

try:
    import zenoh  # noqa: F401
    import zenoh_ros2_sdk  # noqa: F401
except ImportError:
    if os.environ.get("CI"):
        raise
    pytest.skip("eclipse-zenoh and zenoh-ros2-sdk are missing (pip install -e '.[test]')", allow_module_level=True)

from app.bridge import ros2_msgs  # noqa: E402
from app.bridge.remote import faults  # noqa: E402
from app.bridge.remote.arm import CLUTCH, OPERATOR  # noqa: E402
from app.bridge.remote.force import DEVICE_CLASSES  # noqa: E402
from app.bridge.remote.gate import STALE_AFTER, ConnectRefused  # noqa: E402
from app.bridge.remote.ros2 import JOY, POSE, Node, RemoteArm, RemoteMaster  # noqa: E402
from app.recording.ros2 import CdrTemplate  # noqa: E402
from app.sim.rig import Rig  # noqa: E402
from app.sim.scene import load_scene  # noqa: E402
from tests.app.bridge import test_ros2  # noqa: E402
from tests.app.bridge.remote import link_scenarios as scenarios  # noqa: E402

ROOT = Path(__file__).resolve().parents[4]
LISTEN = Path(__file__).with_name("ros2_listen.py")
RATE = 100.0  # Hz: the arm's --rate (the dVRK's default measured_js rate)
CALM = 0.5  # s: the stale bound of the tests not about staleness (a shared machine has gaps over 50 ms)
RELAYED = ("measured_js", "operating_state", "jaw/measured_js", "servo_jp", "jaw/servo_jp", "state_command")
JS_KEY = "0/{ns}/measured_js/sensor_msgs::msg::dds_::JointState_/*"
router = test_ros2.router  # the fixture: a zenoh router of the module's own, in a process of its own


@pytest.fixture(scope="module")
def arm(router, tmp_path_factory):
    """``vfi-teleop crtk ros2`` with psm_left as /PSM1_arm, and the relay serving /PSM1."""
    out = tmp_path_factory.mktemp("arm") / "out.txt"
    env = {**os.environ, "VFI_TELEOP_RT_PRIORITY": "0", "PYTHONPATH": str(ROOT)}
    with open(out, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "app", "crtk", "ros2", "--zenoh", router.endpoint, "--port",
                                 str(test_ros2.free_port()), "--rate", str(RATE), "--map",
                                 "psm_left=PSM1_arm,psm_right=PSM2_arm", "--recordings-dir", str(out.parent / "rec")],
                                cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT)
    relay = None
    try:
        relay = faults.Ros2Relay(arm="PSM1_arm", served="PSM1", topics=RELAYED, endpoint=router.endpoint)
        until(lambda: any("%PSM1_arm%jaw%servo_jp" in t for t in relay.node.tokens()) and "token=" in out.read_text(),
              240, "the arm did not come up:\n" + (out.read_text() if out.exists() else ""))
        until(lambda: relay.received["measured_js"] > 0, 60, "the relay got no measured_js")
        rig = Rig(load_scene("dvrk_peg_transfer"))
        yield {"proc": proc, "relay": relay, "robot": rig.robots[0], "jaw": rig.jaw_range(0), "router": router}
    finally:
        if relay is not None:
            relay.close()
        faults.terminate(proc)


def link(arm, stale_after: float = CALM, **kw) -> RemoteArm:
    a = RemoteArm.for_robot("PSM1", arm["robot"], arm["jaw"], stale_after=stale_after,
                            endpoint=arm["router"].endpoint, **kw)
    a.connect(timeout=20.0)
    return a


def engaged(arm, stale_after: float = CALM) -> RemoteArm:
    a = link(arm, stale_after)
    until(lambda: a.latest() is not None and a.reengage() is None, 10, "the link did not engage")
    return a


def publishers_of(arm, topic: str) -> list[str]:
    """The MP liveliness tokens of ``topic``: the publishers a ROS 2 graph lists."""
    part = "/" + topic.replace("/", "%") + "/"
    return [t for t in arm["relay"].node.tokens() if "/MP/" in t and part in t]


def test_the_links_cdr_reads_what_the_bridge_writes_and_a_corruption_changes_only_what_it_says():
    """The link's readers against the bridge's CDR templates (``ros2_msgs``), the relay's corruption."""
    from app.bridge.remote.ros2 import bool_message, read_joint_state, read_operating_state, string_stamped

    data = ros2_msgs.joint_state(1_700_000_000_123_456_789, ("a", "b"), [0.5, -1.25], [0.1, 0.2])
    assert read_joint_state(data) == (1_700_000_000 + 0.123456789, ("a", "b"), (0.5, -1.25))
    assert read_operating_state(ros2_msgs.operating_state(0, "FAULT", True, False)) == ("FAULT", True)
    assert read_operating_state(ros2_msgs.operating_state(0, "ENABLED", False, True)) == ("ENABLED", False)
    assert ros2_msgs.read_string_stamped(string_stamped(5_000_000_001, "home")) == {"string": "home"}
    assert ros2_msgs.read_bool(bool_message(True)) == {"data": True}
    nan, names = faults.corrupted_cdr(data, "nan"), faults.corrupted_cdr(data, "names")
    stamp, n, q = read_joint_state(nan)
    assert (stamp, n, q[1]) == read_joint_state(data)[:2] + (-1.25,) and q[0] != q[0]
    assert read_joint_state(names) == (read_joint_state(data)[0], ("not_a", "not_b"), (0.5, -1.25))
    assert nan[4:12] == data[4:12]  # the stamp's bytes: unchanged


def test_an_endpoint_zenoh_cannot_use_is_refused_naming_it_and_releases_the_claim():
    from app.bridge.remote.claims import CLAIMS
    from app.bridge.ros2 import ZenohUnavailable

    a = RemoteArm("PSM7", ["a"], [-1.0], [1.0], [1.0], endpoint="127.0.0.1:7447", holder="lab-a")
    with pytest.raises(ZenohUnavailable, match=r"'127.0.0.1:7447' is not a zenoh endpoint; allowed: <protocol>/"):
        a.connect(timeout=1.0)
    assert a.pub == {} and a.node is None and CLAIMS.holder("ros2", "/PSM7") is None


def test_an_arm_that_says_nothing_is_refused_naming_the_topic_and_the_router(router):
    a = RemoteArm("PSM9", ["a"], [-1.0], [1.0], [1.0], endpoint=router.endpoint)
    said = (rf"/PSM9/measured_js: nothing received in 1 s; expected the arm's measured_js \(is the arm's console "
            rf"running on the zenoh router at {router.endpoint}, ROS_DOMAIN_ID 0\?\)")
    with pytest.raises(ConnectRefused, match=said):
        a.connect(timeout=1.0)
    assert a.pub == {} and a.node is None


def test_a_wrong_joint_count_or_wrong_names_are_refused_at_connect_before_any_publisher(arm):
    r = arm["robot"]
    extra = RemoteArm("PSM1", [*r.joint_names, "extra"], [*r.q_min, 0.0], [*r.q_max, 1.0], [*r.qd_max, 1.0],
                      endpoint=arm["router"].endpoint)
    n = len(r.joint_names)
    with pytest.raises(ConnectRefused, match=rf"/PSM1/measured_js: {n} joint positions, expected {n + 1}"):
        extra.connect(timeout=20.0)
    renamed = RemoteArm("PSM1", [f"j{i}" for i in range(n)], r.q_min, r.q_max, r.qd_max,
                        endpoint=arm["router"].endpoint)
    with pytest.raises(ConnectRefused, match=r"/PSM1/measured_js: joints \['.*'\], expected \['j0', 'j1'"):
        renamed.connect(timeout=20.0)
    assert extra.pub == {} and renamed.pub == {} and extra.node is None
    assert publishers_of(arm, "/PSM1/servo_jp") == [] and publishers_of(arm, "/PSM1/state_command") == []
    assert arm["relay"].forwarded["servo_jp"] == 0 and arm["relay"].forwarded["state_command"] == 0


def test_the_link_reads_every_measured_js_of_psm1_at_the_bridges_rate(arm, record_property):
    """Every sample the relay forwards arrives, and the link's rate is the arm's: 1 / the median
    interval of the stamps, against the same figure from a plain zenoh subscriber on /PSM1_arm
    reading the header stamp's bytes itself."""
    stamps: list[float] = []

    def plain_stamp(sample):
        sec, nanosec = struct.unpack_from("<iI", sample.payload.to_bytes(), 4)
        stamps.append(sec + nanosec * 1e-9)

    plain = arm["relay"].node.session.declare_subscriber(JS_KEY.format(ns="PSM1_arm"), plain_stamp)
    a = link(arm)
    try:
        st = scenarios.every_sample_at_the_arms_rate(a, arm["relay"], stamps, RATE, arm["robot"].joint_names,
                                                     record_property)
        assert st["transport"] == "ros2" and st["namespace"] == "/PSM1"
    finally:
        a.close()
        plain.undeclare()


def test_on_sample_gets_every_good_sample_from_the_receive_thread(arm):
    seen = []
    a = link(arm, on_sample=seen.append)
    try:
        until(lambda: len(seen) >= 20, 10, "on_sample was not called")
        assert all(s.names == tuple(arm["robot"].joint_names) for s in seen)
        assert [s.stamp for s in seen] == sorted(s.stamp for s in seen) and a.latest().stamp >= seen[-1].stamp
    finally:
        a.close()


def test_nothing_is_sent_while_the_arm_is_disabled_and_enabled_again_resumes_only_on_reengage(arm):
    with closing(engaged(arm)) as a:
        scenarios.nothing_while_disabled_and_enabled_resumes_only_on_reengage(a, arm["relay"])


def test_the_jaw_follows_its_servo_jp_and_a_nan_angle_is_not_sent(arm):
    with closing(engaged(arm)) as a:
        scenarios.jaw_follows_and_a_nan_angle_is_not_sent(a, arm["relay"], arm["jaw"])


def test_a_nan_or_wrong_names_injected_by_the_relay_hold_with_the_reason(arm):
    with closing(engaged(arm)) as a:
        scenarios.nan_or_wrong_names_hold_with_the_reason(a, arm["relay"])


def test_the_relay_delays_drops_duplicates_and_reorders_and_the_link_is_not_fooled(arm):
    seen: list[tuple[float, float]] = []  # (stamp, wall time received)

    def plain(sample):
        sec, nanosec = struct.unpack_from("<iI", sample.payload.to_bytes(), 4)
        seen.append((sec + nanosec * 1e-9, time.time()))

    sub = arm["relay"].node.session.declare_subscriber(JS_KEY.format(ns="PSM1"), plain)
    with closing(engaged(arm)) as a:
        scenarios.faults_seen_as_such_and_the_link_not_fooled(a, arm["relay"], seen)
        sub.undeclare()


def test_a_sigstopped_arm_goes_stale_within_10_ms_of_the_bound(arm, record_property):
    with closing(engaged(arm, STALE_AFTER)) as a:
        scenarios.sigstopped_arm_stale_within_10_ms(a, arm["proc"].pid, faults, record_property)


def test_a_killed_router_holds_the_link_and_says_so_and_its_return_resumes_nothing(arm, record_property):
    a, router = engaged(arm), arm["router"]
    try:
        before = arm["relay"].forwarded["servo_jp"]
        killed = time.monotonic()
        router.kill()
        until(lambda: any("went away" in w for _, w in a.events()), 10, "the link did not see the router go")
        record_property("router_hold_after_kill_s", next(t for t, w in a.events() if "went away" in w) - killed)
        n = a.received
        time.sleep(1.0)
        record_property("samples_in_1s_without_router", a.received - n)  # zenoh's direct peer links, if any
        held = a.status()["holding"]
        assert f"the zenoh router at {router.endpoint} went away" in held, held
        assert "zenoh router" in a.servo_jp(a.latest().position, 0.01)
        assert "is away" in a.reengage()
        router.start()  # the same port
        until(lambda: any("is back" in w for _, w in a.events()), 60, "the link did not see the router back")
        t = time.monotonic()
        until(lambda: a.latest() is not None and a.latest().received > t, 60, "no fresh measured_js after the router")
        assert "went away" in a.servo_jp(a.latest().position, 0.01)  # fresh samples: still held
        assert arm["relay"].forwarded["servo_jp"] == before
        until(lambda: a.reengage() is None, 10, "the operator could not clutch in again")
        assert a.servo_jp(a.latest().position, 0.01) is None
    finally:
        a.close()


def joy(buttons: list[int]) -> bytes:
    return CdrTemplate(JOY, {"buttons": len(buttons)}, {"buttons": "buttons"}).message({"buttons": buttons})


def test_a_remote_master_sends_the_limited_force_on_body_servo_cf(arm):
    """A CRTK master played by this process (measured_cp at 200 Hz, operator_present): the 46 N eq. (7)
    asked for in the issue leaves saturated at the MTM's 3 N, as zenoh-ros2-sdk reads it, after
    set_cf_orientation_absolute true; the clutch pedal stops it; with the operator gone the force ramps down to 0
    without a step."""
    endpoint, port = arm["router"].endpoint, arm["router"].port
    node = Node("vfi_teleop_test_mtm", endpoint)
    cp, present = node.publisher_of("/MTML/measured_cp", POSE), node.publisher_of(OPERATOR, JOY)
    clutch = node.publisher_of(CLUTCH, JOY)
    m = RemoteMaster("MTML", device="mtm", endpoint=endpoint)
    m.connect()
    listener = subprocess.Popen([sys.executable, str(LISTEN), "listen", str(port), "MTML", json.dumps({"seconds": 6})],
                                cwd=ROOT, stdout=subprocess.PIPE, text=True)

    def stream(seconds):
        out = []
        for _ in range(int(seconds * 200)):
            cp.put(ros2_msgs.pose(time.time_ns(), "MTML_base", (0.0, 0.0, -0.2), (1.0, 0.0, 0.0, 0.0)))
            time.sleep(0.005)
            out.append((m.driving(), *m.send_force([0.0, 0.0, 46.0], 0.005)))
        return out

    try:
        assert listener.stdout.readline().strip() == "ready"
        until(lambda: m.pub["servo_cf"].matching() and cp.matching(), 30, "the SDK's subscriber is not matched")
        until(lambda: (present.put(joy([1])), m.watch.present)[1], 10, "operator_present did not arrive")
        sent = stream(1.0)
        assert sent[-1][0] is None and sent[-1][2] is True  # driving, saturated
        assert sent[-1][1] == pytest.approx((0.0, 0.0, DEVICE_CLASSES["mtm"]))
        until(lambda: (clutch.put(joy([1])), m.clutch)[1], 10, "the clutch did not arrive")
        assert m.driving() == "clutch pressed"
        until(lambda: (clutch.put(joy([0])), not m.clutch)[1], 10, "the clutch release did not arrive")
        until(lambda: (present.put(joy([0])), not m.watch.present)[1], 10, "the release did not arrive")
        out = stream(0.5)
        sent += out
        assert all(why == "operator_present released" for why, _, _ in out) and out[-1][1] == (0.0, 0.0, 0.0)
        got = json.loads(listener.communicate(timeout=60)[0].splitlines()[-1])
        forces = [f[2] for f in got["forces"]]
        assert got["absolute"] and all(got["absolute"]), got["absolute"]
        assert len(forces) > 100 and max(forces) == pytest.approx(DEVICE_CLASSES["mtm"]) and forces[-1] == 0.0
        assert all(f[0] == 0.0 and f[1] == 0.0 for f in got["forces"])
        zs = [f[2] for _, f, _ in sent]
        assert max(abs(a - b) for a, b in zip(zs, zs[1:])) <= m.force.rate * 0.005 * (1 + 1e-9)  # no step
    finally:
        m.close()
        node.close()
        if listener.poll() is None:
            listener.kill()
            listener.wait()


def test_a_fault_the_relay_cannot_make_is_refused_naming_what_it_can(arm):
    scenarios.a_fault_the_relay_cannot_make_is_refused(arm["relay"])


def test_a_killed_arm_holds_the_link(arm):
    a = engaged(arm)
    try:
        faults.kill(arm["proc"].pid)
        arm["proc"].wait(10)
        until(lambda: a.gate.held is not None and "stale" in a.gate.held, 5, "the link did not hold")
        assert "stale" in a.servo_jp(a.latest().position, 0.01) and "stale" in a.status()["holding"]
    finally:
        a.close()
