"""The bridge's endoscope images on ROS 1: `vfi-teleop crtk ros1 --image-rate 5` against a real
roscore; a rospy subscriber (Debian's /usr/bin/python3, ``image_ros1_client.py``) receives JPEGs
that decode to the camera's resolution and show what camera.jpg shows, and a CameraInfo whose K
is the camera's (``image_check``)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.app.bridge.image_check import check_received
from tests.app.bridge.test_ros1 import ROOT, SYSTEM_PYTHON, Roscore, free_port, topics
from tests.polling import until

pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")

CLIENT = Path(__file__).with_name("image_ros1_client.py")


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    core = Roscore(tmp_path_factory.mktemp("roshome"))
    core.start()
    yield core
    core.kill()


@pytest.fixture(scope="module")
def bridge(ros, tmp_path_factory):
    port = free_port()
    env = {**os.environ, "ROS_MASTER_URI": ros.uri, "ROS_HOME": str(ros.home), "VFI_TELEOP_RT_PRIORITY": "0",
           "PYTHONPATH": str(ROOT)}
    out = tmp_path_factory.mktemp("bridge") / "out.txt"
    with open(out, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "app", "crtk", "ros1", "--port", str(port), "--rate", "50",
                                 "--image-rate", "5", "--recordings-dir", str(out.parent / "rec")], cwd=ROOT, env=env,
                                stdout=f, stderr=subprocess.STDOUT)
    try:
        until(lambda: "/endoscope/left/camera_info" in topics(ros.uri) and "token=" in out.read_text(), 240,
              "the bridge's image topics did not come up:\n" + (out.read_text() if out.exists() else ""))
        yield {"proc": proc, "base": f"http://127.0.0.1:{port}", "out": out}
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_a_rospy_subscriber_gets_the_images_and_camera_info(ros, bridge):
    assert re.search("/endoscope/right/", " ".join(topics(ros.uri))) is None  # a mono camera: the left eye only
    env = {**os.environ, "ROS_MASTER_URI": ros.uri, "ROS_HOME": str(ros.home)}
    env.pop("VIRTUAL_ENV", None)
    env.pop("PYTHONPATH", None)
    run = subprocess.run([SYSTEM_PYTHON, str(CLIENT), "endoscope", json.dumps({"count": 3, "timeout": 90})],
                         env=env, capture_output=True, text=True, timeout=150)
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"the client printed nothing:\n{run.stdout}\n{run.stderr}"
    out = json.loads(lines[-1])
    assert "failed" not in out, out
    check_received(out, bridge["base"])
