"""The bridge's endoscope images on ROS 2: `vfi-teleop crtk ros2 --image-rate 5` on a zenoh router;
a zenoh-ros2-sdk subscriber (``image_ros2_client.py``) receives JPEGs that decode to the camera's
resolution and show what camera.jpg shows, and a CameraInfo whose K is the camera's
(``image_check``); the topics' tokens carry ROS 2's type names and hashes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.app.bridge.image_check import check_received
from tests.app.bridge.test_ros2 import ROOT, free_port, graph, router, stop, tokens  # noqa: F401 - fixtures
from tests.polling import until

pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")

from app.recording import msgdef  # noqa: E402

CLIENT = Path(__file__).with_name("image_ros2_client.py")


@pytest.fixture(scope="module")
def bridge(router, graph, tmp_path_factory):  # noqa: F811 - the imported fixtures
    port = free_port()
    env = {**os.environ, "VFI_TELEOP_RT_PRIORITY": "0", "PYTHONPATH": str(ROOT)}
    out = tmp_path_factory.mktemp("bridge") / "out.txt"
    with open(out, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "app", "crtk", "ros2", "--zenoh", router.endpoint, "--port",
                                 str(port), "--rate", "50", "--image-rate", "5", "--recordings-dir",
                                 str(out.parent / "rec")], cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT)
    try:
        until(lambda: any("%endoscope%left%camera_info" in t for t in tokens(graph)) and "token=" in out.read_text(),
              240, "the bridge's image topics did not come up:\n" + (out.read_text() if out.exists() else ""))
        yield {"proc": proc, "base": f"http://127.0.0.1:{port}", "out": out}
    finally:
        stop(proc)


def test_the_image_topics_have_ros2s_types(bridge, graph):  # noqa: F811
    found = tokens(graph)
    image = f"sensor_msgs::msg::dds_::CompressedImage_/{msgdef.type_hash('sensor_msgs/msg/CompressedImage')}"
    info = f"sensor_msgs::msg::dds_::CameraInfo_/{msgdef.type_hash('sensor_msgs/msg/CameraInfo')}"
    assert any(f"/MP/%/%/vfi_teleop/%endoscope%left%image_raw%compressed/{image}/" in t for t in found)
    assert any(f"/MP/%/%/vfi_teleop/%endoscope%left%camera_info/{info}/" in t for t in found)


def test_a_zenoh_ros2_sdk_subscriber_gets_the_images_and_camera_info(router, bridge):  # noqa: F811
    run = subprocess.run([sys.executable, str(CLIENT), "images", str(router.port), "endoscope",
                          json.dumps({"count": 3, "timeout": 90})], capture_output=True, text=True, timeout=150,
                         cwd=ROOT)
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"the client printed nothing:\n{run.stdout}\n{run.stderr}"
    out = json.loads(lines[-1])
    assert "failed" not in out, out
    check_received(out, bridge["base"])
