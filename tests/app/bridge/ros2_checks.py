"""What the ROS 2 scenarios of ``ros2_client.py`` must show, on either middleware (test_ros2.py on zenoh,
test_ros2_dds.py on DDS): one check a scenario, of the JSON object the client printed."""

from __future__ import annotations

import math
import time

SERVO = {"offset": [0.004, 0.003, 0.0], "seconds": 3.0}
THROUGH_THE_BOARD = {"offset": [0.0, 0.0, -0.1], "seconds": 3.0}


def read(out: dict) -> None:
    """measured_cp in the world frame, a unit quaternion, finite, stamped now; the robot ENABLED."""
    assert out["frame"] == "world" and out["state"] == "ENABLED"
    assert abs(math.hypot(*out["xyzw"]) - 1.0) < 1e-9
    assert all(math.isfinite(v) for v in out["position"]) and abs(out["stamp"] - time.time()) < 60


def servo(out: dict) -> None:
    """A servo_cp stream 5 mm away: the tool reaches the goal within 0.1 mm, nothing said on error."""
    assert math.dist(out["start"], out["goal"]) > 4e-3
    assert math.dist(out["end"], out["goal"]) < 1e-4, out
    assert out["errors"] == []


def through_the_board(out: dict) -> None:
    """Problem (6) holds: 10 cm down, the tool stops at the board's safe distance (1 mm above)."""
    assert out["start"][2] - out["end"][2] > 0.02  # it went down, to the board
    assert out["end"][2] - out["goal"][2] > 0.05  # and not through it
    assert out["violation"] < 1e-6 and out["constraints"] > 0


def bad(out: dict) -> None:
    """Each bad command refused on error, saying what and what is allowed; the tool did not move."""
    said = out["said"]
    assert "servo_cp" in said["nan"] and "finite" in said["nan"]
    assert "unit quaternion" in said["quaternion"]
    assert "frame_id 'camera'" in said["frame"]
    assert "servo_jp" in said["joints"] and "got 2" in said["joints"]
    assert "unknown 'dance'" in said["state"] and "allowed" in said["state"]
    assert math.dist(out["start"], out["end"]) < 1e-9
