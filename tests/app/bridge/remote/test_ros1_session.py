"""A session teleoperating a remote arm over ROS 1 (``vfi-teleop teleop ros1``), as a lab runs it.

Four processes and Debian's roscore: ``vfi-teleop crtk ros1`` plays the dVRK (its psm_left as
``/PSM1``, at the dVRK's 100 Hz); ``vfi-teleop teleop ros1 --arm psm_left=PSM1 --master left=MTML``
is the session under test; ``ros_peer`` plays the operator's MTML and pedals and watches the topics
(rospy: one node a process, so none in pytest's). Tests run in file order and share the processes.
Numbers against the math (the motion scale), orderings of stamps, counts; no speeds.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from tests.polling import until

if shutil.which("roscore") is None:
    if os.environ.get("CI"):
        raise RuntimeError("roscore is missing: .ci/run installs ros-core and python3-rospy")
    pytest.skip("ROS 1 is not installed (apt-get install ros-core python3-rospy python3-sensor-msgs)",
                allow_module_level=True)

from app.bridge.remote import faults  # noqa: E402
from app.sim.scene import load_scene  # noqa: E402
from tests.app.bridge.test_ros1 import Roscore, free_port, topics  # noqa: E402

ROOT = Path(__file__).resolve().parents[4]
STALE = 0.5  # s: the teleop's --stale-after (this shared machine, at a load of 15, has 100 Hz gaps past 250 ms)
SCALE = 0.5  # the scene's motion scale
START = np.array(load_scene("dvrk_peg_transfer").masters[0].start.position)


def _env(ros) -> dict:
    return {**os.environ, "ROS_MASTER_URI": ros.uri, "ROS_HOME": str(ros.home), "VFI_TELEOP_RT_PRIORITY": "0",
            "PYTHONPATH": str(ROOT)}


class Proc:
    """A ``vfi-teleop`` process whose output goes to a file."""

    def __init__(self, ros, out: Path, *argv: str):
        self.out, self.port = out, free_port()
        with open(out, "w") as f:
            self.proc = subprocess.Popen([sys.executable, "-m", "app", *argv, "--port", str(self.port),
                                          "--recordings-dir", str(out.parent / "rec")], cwd=ROOT, env=_env(ros),
                                         stdout=f, stderr=subprocess.STDOUT)

    def text(self) -> str:
        return self.out.read_text() if self.out.exists() else ""

    def token(self) -> str:
        return self.text().split("token=")[1].split()[0]

    def http(self, method: str, path: str, body: dict | None = None) -> bytes:
        req = urllib.request.Request(f"http://127.0.0.1:{self.port}{path}", method=method,
                                     data=None if body is None else json.dumps(body).encode(),
                                     headers={"X-Operator-Token": self.token(), "Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.read()


def teleop(ros, out: Path, *extra: str) -> Proc:
    return Proc(ros, out, "teleop", "ros1", "--arm", "psm_left=PSM1", "--master", "left=MTML", "--stale-after",
                str(STALE), *extra)


class Peer:
    def __init__(self, ros):
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.app.bridge.remote.ros_peer"], cwd=ROOT,
                                     env=_env(ros), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert json.loads(self.proc.stdout.readline()) == {"ready": True}

    def __call__(self, op: str, **kw) -> dict:
        self.proc.stdin.write(json.dumps({"op": op, **kw}) + "\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def clutch_in(self) -> None:
        """The operator presses the clutch pedal and releases it (what re-engages a held arm)."""
        self("pedal", topic="clutch", pressed=True)
        time.sleep(0.3)
        self("pedal", topic="clutch", pressed=False)

    def sent_after(self, seconds: float) -> int:
        """servo_jp messages that reached the arm within ``seconds`` from now."""
        before = self("get")["servo_jp"]
        time.sleep(seconds)
        return self("get")["servo_jp"] - before


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    core = Roscore(tmp_path_factory.mktemp("roshome"))
    core.start()
    yield core
    core.kill()


@pytest.fixture(scope="module")
def arm(ros, tmp_path_factory):
    """The dVRK played by ``vfi-teleop crtk ros1``: psm_left as /PSM1 at 100 Hz; its own masters out of the way."""
    p = Proc(ros, tmp_path_factory.mktemp("arm") / "out.txt", "crtk", "ros1", "--rate", "100", "--map",
             "psm_left=PSM1,psm_right=PSM2,left=SIM_MTML,right=SIM_MTMR")
    try:
        until(lambda: "/PSM1/measured_js" in topics(ros.uri) and "token=" in p.text(), 240,
              "the arm did not come up:\n" + p.text())
        yield p
    finally:
        faults.terminate(p.proc)


@pytest.fixture(scope="module")
def peer(ros, arm):
    p = Peer(ros)
    p("pose", position=START.tolist())
    p("pedal", topic="operator_present", pressed=True)
    yield p
    p.proc.kill()
    p.proc.wait()


@pytest.fixture(scope="module")
def session(ros, arm, peer, tmp_path_factory):
    p = teleop(ros, tmp_path_factory.mktemp("teleop") / "out.txt")
    try:
        until(lambda: "arm psm_left linked" in p.text() and "token=" in p.text(), 240,
              "the teleop session did not link:\n" + p.text())
        yield p
    finally:
        faults.terminate(p.proc)


def engage(peer, session=None) -> None:
    """Clutch in until servo_jp flows (a pedal event sent before the session's subscriber connected is
    not seen: the latched pedal then says only "released")."""
    until(lambda: peer.clutch_in() or peer.sent_after(0.3) > 10, 60, "servo_jp did not start after the clutch-in:\n"
          + ("" if session is None else session.text()[-3000:]))


def test_nothing_is_sent_before_the_operator_clutches_in_then_the_tip_follows_the_master_scaled(session, peer):
    assert peer("get")["servo_jp"] == 0 and peer.sent_after(1.0) == 0
    engage(peer, session)
    time.sleep(1.0)
    tip0 = np.array(peer("get")["measured_cp"])
    peer("pose", position=(START + [0.0, 0.02, 0.0]).tolist())
    until(lambda: np.linalg.norm(np.array(peer("get")["measured_cp"]) - tip0) > 0.0095, 30,
          f"the tip did not move: {peer('get')}\n{session.text()[-3000:]}")
    time.sleep(1.5)
    seen = peer("get")
    moved = np.linalg.norm(np.array(seen["measured_cp"]) - tip0)
    assert moved == pytest.approx(SCALE * 0.02, abs=5e-4), moved
    assert np.all(np.isfinite(seen["servo_jp_last"])) and np.all(np.isfinite(seen["servo_cf"]))


def test_a_disabled_arm_gets_nothing_and_enable_resumes_only_on_clutch_in(session, peer):
    peer("state", command="disable")
    until(lambda: peer("get")["operating_state"] == "DISABLED", 10, "the arm did not disable")
    time.sleep(0.3)
    assert peer.sent_after(1.0) == 0
    peer("state", command="enable")
    until(lambda: peer("get")["operating_state"] == "ENABLED", 10, "the arm did not enable")
    assert peer.sent_after(1.0) == 0  # fresh states resume nothing by themselves
    engage(peer, session)


def test_a_stopped_arm_holds_from_the_stale_bound_and_clutch_in_resumes(session, arm, peer, record_property):
    faults.stop(arm.proc.pid)
    try:
        time.sleep(STALE + 0.3)
        seen = peer("get")
        assert peer.sent_after(1.0) == 0
    finally:
        faults.resume(arm.proc.pid)
    # the bound counts from the last sample's receive time (the link's; this peer got it alongside), not
    # from the arm's stamp, which also holds the message's time in transit
    late = seen["servo_jp_stamp"] - seen["measured_js_received"]
    record_property("last_servo_jp_after_last_measured_js_s", late)
    assert late <= STALE + 0.01, late
    until(lambda: peer("get")["measured_js_stamp"] > seen["measured_js_stamp"], 10, "the arm did not resume")
    assert peer.sent_after(1.0) == 0  # fresh measurements resume nothing by themselves
    engage(peer, session)


def test_a_recording_of_the_remote_session_replays_bit_for_bit(session, peer, tmp_path):
    rid = json.loads(session.http("POST", "/api/sessions/default/recordings"))["id"]
    for k in range(20):
        peer("pose", position=(START + [0.0, 0.02 - 0.0005 * k, 0.0]).tolist())
        time.sleep(0.05)
    session.http("POST", f"/api/sessions/default/recordings/{rid}/stop")
    path = tmp_path / "remote.mcap"
    path.write_bytes(session.http("GET", f"/api/sessions/default/recordings/{rid}"))
    check = subprocess.run([sys.executable, "-m", "app", "replay", "--check", str(path)], cwd=ROOT,
                           env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=600)
    assert check.returncode == 0, check.stdout + check.stderr
    assert "bit for bit the same" in check.stdout


def test_a_second_session_naming_the_same_arm_is_refused_with_the_holder(ros, session, tmp_path):
    other = teleop(ros, tmp_path / "out.txt", "--session", "second")
    assert other.proc.wait(120) == 2
    assert f"ros1 /PSM1: held by session default (pid {session.proc.pid})" in other.text(), other.text()


def test_a_stopped_session_says_its_measurement_to_command_latency(session, record_property):
    faults.terminate(session.proc)
    line = next(x for x in session.text().splitlines() if "measured_js -> servo_jp over" in x)
    record_property("latency", line)
    print(line)  # the figure the report quotes (pytest -rA shows it)
    assert "received to sent median" in line and "p99" in line


def test_a_killed_session_leaves_the_arm_holding_its_last_setpoint(ros, arm, peer, tmp_path):
    p = teleop(ros, tmp_path / "out.txt")
    try:
        until(lambda: "arm psm_left linked" in p.text(), 240, "the teleop session did not link:\n" + p.text())
        assert peer.sent_after(0.5) == 0
        engage(peer, p)
        peer("pose", position=(START + [0.0, 0.01, 0.005]).tolist())
        time.sleep(0.5)
        faults.kill(p.proc.pid)
        p.proc.wait()
    finally:
        faults.terminate(p.proc)
    last = np.array(peer("get")["servo_jp_last"])
    time.sleep(1.5)
    q1 = np.array(peer("get")["measured_js"])
    time.sleep(1.0)
    q2 = np.array(peer("get")["measured_js"])
    assert np.max(np.abs(q1 - last)) < 1e-4, (q1, last)
    assert np.max(np.abs(q2 - q1)) < 1e-6, (q1, q2)
