"""`vfi-teleop crtk ros1` against a real ROS 1 master (Debian's roscore), driven by clients that
call what crtk_python_client calls (``ros1_client.py``, run by Debian's /usr/bin/python3).

One roscore and one bridged server for the module (starting them takes seconds); the tests
run in file order and each moves a robot a little from where the last one left it. Numbers,
not timings: poses reached (m), forces against eq. (7) (N), refusals said on ``error``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import httpx
import pytest

from tests.polling import until

ROOT = Path(__file__).resolve().parents[3]
CLIENT = Path(__file__).with_name("ros1_client.py")
PACKAGES = ROOT / "app" / "bridge" / "ros1_pkg"
SYSTEM_PYTHON = "/usr/bin/python3"

if shutil.which("roscore") is None:
    if os.environ.get("CI"):
        raise RuntimeError("roscore is missing: .ci/run installs ros-core and python3-rospy")
    pytest.skip("ROS 1 is not installed (apt-get install ros-core python3-rospy python3-geometry-msgs "
                "python3-sensor-msgs python3-pykdl)", allow_module_level=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def master_pid(uri: str) -> int | None:
    try:
        return xmlrpc.client.ServerProxy(uri).getPid("/test")[2]
    except OSError:
        return None


class Roscore:
    """A roscore of the test's own (its port, its ROS_HOME), started and killed for real."""

    def __init__(self, tmp: Path):
        self.port, self.home = free_port(), tmp
        self.uri = f"http://127.0.0.1:{self.port}"
        self.proc = None

    def start(self) -> None:
        env = {**os.environ, "ROS_HOME": str(self.home), "ROS_MASTER_URI": self.uri}
        self.proc = subprocess.Popen(["roscore", "-p", str(self.port)], env=env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, start_new_session=True)
        until(lambda: master_pid(self.uri), 30, "roscore did not start")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        until(lambda: master_pid(self.uri) is None, 10, "roscore did not stop")


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    core = Roscore(tmp_path_factory.mktemp("roshome"))
    core.start()
    yield core
    core.kill()


def topics(uri: str) -> set[str]:
    try:
        pubs = xmlrpc.client.ServerProxy(uri).getSystemState("/test")[2][0]
    except OSError:
        return set()
    return {t for t, nodes in pubs if nodes}


@contextlib.contextmanager
def crtk_ros1(ros, folder: Path, args: list[str], ready: str):
    """`vfi-teleop crtk ros1 ARGS` on ``ros``, up once the topic ``ready`` is registered: yields
    {"proc", "base", "token", "out"}; stopped (SIGTERM) at the end."""
    port = free_port()
    env = {**os.environ, "ROS_MASTER_URI": ros.uri, "ROS_HOME": str(ros.home), "VFI_TELEOP_RT_PRIORITY": "0",
           "PYTHONPATH": str(ROOT)}
    out = folder / "out.txt"
    with open(out, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "app", "crtk", "ros1", "--port", str(port), *args,
                                 "--recordings-dir", str(folder / "rec")], cwd=ROOT, env=env, stdout=f,
                                stderr=subprocess.STDOUT)
    try:
        until(lambda: ready in topics(ros.uri) and "token=" in out.read_text(), 240,
              "the bridge did not come up:\n" + (out.read_text() if out.exists() else ""))
        token = re.search(r"token=([\w-]+)", out.read_text()).group(1)
        yield {"proc": proc, "base": f"http://127.0.0.1:{port}", "token": token, "out": out}
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture(scope="module")
def bridge(ros, tmp_path_factory):
    # the constraints publisher is the bridge's last (naming.topic_table): every other one is registered too;
    # no images (test_ros1_images.py): their rendering would share these 2 cores with the control process
    with crtk_ros1(ros, tmp_path_factory.mktemp("bridge"), ["--rate", "200", "--image-rate", "0"],
                   "/vfi_teleop/constraints") as b:
        yield b


def client(ros, scenario: str, ns: str, args: dict | None = None, timeout: float = 90) -> dict:
    env = {**os.environ, "ROS_MASTER_URI": ros.uri, "ROS_HOME": str(ros.home), "PYTHONPATH": str(PACKAGES)}
    env.pop("VIRTUAL_ENV", None)
    run = subprocess.run([SYSTEM_PYTHON, str(CLIENT), scenario, ns, json.dumps(args or {})], env=env,
                         capture_output=True, text=True, timeout=timeout)
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"the client printed nothing:\n{run.stdout}\n{run.stderr}"
    out = json.loads(lines[-1])
    assert "failed" not in out, out["failed"]
    return out


def dist(a, b) -> float:
    return math.dist(a, b)


def test_the_topics_of_a_dvrk_are_there(ros, bridge):
    names = topics(ros.uri)
    for ns in ("PSM1", "PSM2"):
        for t in ("measured_js", "measured_cp", "setpoint_js", "setpoint_cp", "jaw/measured_js", "jaw/setpoint_js",
                  "operating_state", "error", "warning", "status"):
            assert f"/{ns}/{t}" in names
    for ns in ("MTML", "MTMR"):
        assert f"/{ns}/servo_cf" in names
    assert "/vfi_teleop/constraints" in names


def test_servo_cp_example_the_tip_follows_the_path(ros, bridge):
    out = client(ros, "servo_cp", "PSM1", {"amplitude": 0.01, "samples": 400})
    assert dist(out["setpoint_end"], out["start"]) < 1e-3  # the cosine ends where it started
    assert dist(out["end"], out["start"]) < 1e-3
    worst = max(dist(goal, tip) for goal, tip in out["path"])
    assert worst < 3e-3, worst  # 20 mm of path at 200 Hz, the tip within 3 mm of the command


def test_move_cp_example_waits_until_each_goal_is_reached(ros, bridge):
    out = client(ros, "move_cp", "PSM1", {"amplitude": 0.01})
    for m in out["moves"]:
        assert m["waited"] and m["busy_after_command"]
        assert dist(m["setpoint"], m["goal"]) < 1e-6  # busy ends when the setpoint is at the goal
        assert dist(m["measured"], m["goal"]) < 1e-3
    assert dist(out["moves"][-1]["measured"], out["start"]) < 1e-3


def test_servo_jp_example_the_joints_follow(ros, bridge):
    out = client(ros, "servo_jp", "PSM2", {"amplitude": math.radians(3), "samples": 400})
    peak_error = max(abs(a - b) for a, b in zip(out["peak"], out["peak_measured"]))
    assert peak_error < 2e-3, (out["peak"], out["peak_measured"])
    assert max(abs(a - b) for a, b in zip(out["end"], out["start"])) < math.radians(0.3)


def test_bad_input_is_refused_on_error_and_nothing_moves(ros, bridge):
    out = client(ros, "bad", "PSM2")
    e = out["errors"]
    assert "finite" in e["nan"] and "servo_cp" in e["nan"]
    assert "unit quaternion" in e["non_unit"]
    assert "frame_id 'camera'" in e["frame"]
    assert "expected 6 numbers, got 3" in e["length"]
    assert "unknown 'dance'" in e["state"] and "allowed" in e["state"]
    assert out["moved_m"] < 1e-9 and out["joints_moved"] < 1e-9
    assert out["state"] == "ENABLED"


def test_a_script_that_stops_sending_servo_cp_holds(ros, bridge):
    out = client(ros, "hold", "PSM1")
    assert dist(out["after_0_5s"], out["last_command"]) < 1e-4
    assert dist(out["after_1_5s"], out["after_0_5s"]) < 1e-6  # no drift


def test_a_dvrk_console_drives_a_master_and_feels_eq7(ros, bridge):
    """MTML pushed 10 cm down: the tool (motion scale 1/2) stops at the board, 1 mm above it,
    and servo_cf is eq. (7): -eta_f (t_d - t) / s, eta_f = 350 N/m, s = 0.5."""
    state = httpx.get(f"{bridge['base']}/api/sessions/default/state").json()
    left = next(m for m in state["masters"] if m["name"] == "left")
    out = client(ros, "mtm", "MTML", {"robot": "PSM1", "start": left["position"], "wxyz": left["wxyz"],
                                      "step": [0.0, 0.0, -0.1]})
    assert out["tip_moved"][2] < -0.02  # it followed down until the board
    assert out["force_frame"] == "MTML_base"
    robot = httpx.get(f"{bridge['base']}/api/sessions/default/robots/psm_left").json()
    t, t_d = robot["measured_cp"]["position"], robot["setpoint_cp"]["position"]
    expected = [-350.0 * (b - a) / 0.5 for a, b in zip(t, t_d)]
    assert out["force"][2] > 5.0
    assert max(abs(a - b) for a, b in zip(out["force"], expected)) < 0.05 * abs(expected[2]) + 0.1
    assert out["clutched_moved"] < 1e-6  # clutched, the hand moves and the tool does not


def test_the_master_going_away_and_coming_back(ros, bridge):
    ros.kill()
    time.sleep(1.5)
    ros.start()
    until(lambda: "/PSM1/measured_cp" in topics(ros.uri), 30, "the bridge did not register again")
    out = client(ros, "connect", "PSM1")  # a client that starts after the restart finds the topics
    assert len(out["measured_cp"]) == 3
    assert bridge["proc"].poll() is None


def test_a_restarting_session_is_said_on_status(ros, bridge):
    env = {**os.environ, "ROS_MASTER_URI": ros.uri, "PYTHONPATH": str(PACKAGES)}
    listen = subprocess.Popen([SYSTEM_PYTHON, str(CLIENT), "listen", "PSM1", json.dumps({"seconds": 6})], env=env,
                              stdout=subprocess.PIPE, text=True)
    time.sleep(2.0)
    pid = httpx.get(f"{bridge['base']}/api/sessions/default").json()["control"]["pid"]
    os.kill(pid, signal.SIGKILL)
    out = json.loads(listen.communicate(timeout=60)[0].splitlines()[-1])
    text = " | ".join(out["status"])
    assert "restarting" in text and "runs again" in text, text
    after = client(ros, "connect", "PSM1")
    assert len(after["measured_cp"]) == 3
