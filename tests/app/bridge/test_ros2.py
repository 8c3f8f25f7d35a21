"""`vfi-teleop crtk ros2` (rmw_zenoh's wire format) against zenoh-ros2-sdk, an implementation of
that format independent of ours, through a zenoh router of the test's own (``app.bridge.zenohd``
in a process of its own on a free port, killed for real). No ROS 2 installation: what a
rmw_zenoh_cpp node would see is checked as the key expressions and liveliness tokens below.

One router and one bridged server for the module; the tests run in file order. Numbers, not
timings: poses reached (m), refusals said on ``error``.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
CLIENT = Path(__file__).with_name("ros2_client.py")

try:
    import zenoh
    import zenoh_ros2_sdk  # noqa: F401
except ImportError:
    if os.environ.get("CI"):
        raise
    pytest.skip("eclipse-zenoh and zenoh-ros2-sdk are missing (pip install -e '.[test]')", allow_module_level=True)

from app.recording import msgdef  # noqa: E402
from tests.app.bridge import ros2_checks as checks  # noqa: E402
from tests.polling import until  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc, sig=signal.SIGTERM, timeout: float = 20) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class Router:
    """A zenoh router in a process of its own (``python -m app.bridge.zenohd``)."""

    def __init__(self):
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.proc = None

    def start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "app.bridge.zenohd", self.endpoint], cwd=ROOT,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        line = self.proc.stdout.readline()
        assert "routing on" in line, line

    def kill(self) -> None:
        stop(self.proc, signal.SIGKILL)


@pytest.fixture(scope="module")
def router():
    r = Router()
    r.start()
    yield r
    r.kill()


@pytest.fixture(scope="module")
def graph(router):
    """A plain zenoh session on the router: what a ROS 2 node's session sees of the graph."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([router.endpoint]))
    s = zenoh.open(conf)
    yield s
    s.close()


def tokens(session) -> list[str]:
    try:
        return [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=5.0) if r.ok]
    except Exception:  # noqa: BLE001 - the router is away
        return []


@pytest.fixture(scope="module")
def bridge(router, graph, tmp_path_factory):
    port = free_port()
    env = {**os.environ, "VFI_TELEOP_RT_PRIORITY": "0", "PYTHONPATH": str(ROOT)}
    out = tmp_path_factory.mktemp("bridge") / "out.txt"
    with open(out, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "app", "crtk", "ros2", "--zenoh", router.endpoint, "--port",
                                 str(port), "--rate", "200", "--image-rate", "0", "--recordings-dir",
                                 str(out.parent / "rec")], cwd=ROOT,
                                env=env, stdout=f, stderr=subprocess.STDOUT)
    try:
        # the last topic the bridge opens: every token is declared once it is there
        last = "%footpedals%coag"
        until(lambda: any(last in t for t in tokens(graph)) and "token=" in out.read_text(), 240,
                   "the bridge did not come up:\n" + (out.read_text() if out.exists() else ""))
        yield {"proc": proc, "out": out}
    finally:
        stop(proc)


def client(router, scenario: str, ns: str, args: dict | None = None, timeout: float = 120) -> dict:
    run = subprocess.run([sys.executable, str(CLIENT), scenario, str(router.port), ns, json.dumps(args or {})],
                         capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"the client printed nothing:\n{run.stdout}\n{run.stderr}"
    out = json.loads(lines[-1])
    assert "failed" not in out, out
    return out


def test_the_graph_is_rmw_zenohs(bridge, graph):
    """The node's token and one per topic, with the type names and RIHS01 hashes of ROS 2."""
    found = tokens(graph)
    node = [t for t in found if "/NN/" in t and t.endswith("/vfi_teleop")]
    assert len(node) == 1 and re.fullmatch(r"@ros2_lv/0/[0-9a-f]+/0/0/NN/%/%/vfi_teleop", node[0]), node
    pose = f"geometry_msgs::msg::dds_::PoseStamped_/{msgdef.type_hash('geometry_msgs/msg/PoseStamped')}"
    for ns in ("PSM1", "PSM2"):
        assert any(f"/MP/%/%/vfi_teleop/%{ns}%measured_cp/{pose}/::,10:,:,:,," in t for t in found)
        assert any(f"/MS/%/%/vfi_teleop/%{ns}%servo_cp/{pose}/" in t for t in found)
        assert any(f"/MP/%/%/vfi_teleop/%{ns}%operating_state/crtk_msgs::msg::dds_::OperatingState_/" in t
                   for t in found)
    assert any("/MP/%/%/vfi_teleop/%MTML%servo_cf/geometry_msgs::msg::dds_::WrenchStamped_/" in t for t in found)
    assert any("%vfi_teleop%constraints/vfi_teleop_msgs::msg::dds_::Constraints_/" in t for t in found)


def test_its_subscriber_reads_measured_cp(router, bridge):
    checks.read(client(router, "read", "PSM1"))


def test_its_servo_cp_moves_the_tool(router, bridge):
    checks.servo(client(router, "servo_cp", "PSM1", checks.SERVO))


def test_a_servo_cp_through_the_board_leaves_the_tool_at_it(router, bridge):
    """Problem (6) holds: 10 cm down, the tool stops at the board's safe distance."""
    checks.through_the_board(client(router, "servo_cp", "PSM1", checks.THROUGH_THE_BOARD))


def test_bad_input_is_refused_on_error_and_nothing_moves(router, bridge):
    checks.bad(client(router, "bad", "PSM2"))
    assert bridge["proc"].poll() is None


def test_the_router_going_away_and_coming_back(router, bridge, graph):
    router.kill()
    until(lambda: "zenoh router" in bridge["out"].read_text() and "went away" in bridge["out"].read_text(),
               30, "the bridge did not say the router went away")
    router.start()  # the same port
    until(lambda: any("%PSM1%measured_cp" in t for t in tokens(graph)), 60,
               "the bridge's topics did not come back")
    out = client(router, "servo_cp", "PSM1", {"offset": [-0.002, 0.0, 0.003], "seconds": 2.0})
    assert math.dist(out["end"], out["goal"]) < 1e-4, out  # a client started after the restart drives it
    assert bridge["proc"].poll() is None
    assert "connected to the zenoh router" in bridge["out"].read_text()
