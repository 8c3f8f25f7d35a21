"""The bridge's endoscope images on ROS 1: `vfi-teleop crtk ros1 --image-rate 5` against a real
roscore; a rospy subscriber (Debian's /usr/bin/python3, ``image_ros1_client.py``) receives JPEGs
that decode to the camera's resolution and show what camera.jpg shows, and a CameraInfo whose K
is the camera's (``image_check``)."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest

from tests.app.bridge.image_check import check_received
from tests.app.bridge.test_ros1 import SYSTEM_PYTHON, crtk_ros1, ros, topics  # noqa: F401 - the ros fixture

pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")

CLIENT = Path(__file__).with_name("image_ros1_client.py")


@pytest.fixture(scope="module")
def bridge(ros, tmp_path_factory):  # noqa: F811 - the imported fixture
    with crtk_ros1(ros, tmp_path_factory.mktemp("bridge"), ["--rate", "50", "--image-rate", "5"],
                   "/endoscope/left/camera_info") as b:
        yield b


def test_a_rospy_subscriber_gets_the_images_and_camera_info(ros, bridge):  # noqa: F811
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
