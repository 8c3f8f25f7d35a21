"""The tests' scenarios of the ROS 2 client (``app/tools/crtk_ros2_client.py``: zenoh-ros2-sdk,
given the bridge's .msg folder). One process per run; one JSON object printed.

    python ros2_client.py SCENARIO PORT NAMESPACE [ARGS as JSON]

With ``VFI_TEST_RMW=dds`` the client is a Cyclone DDS participant (``app/tools/crtk_dds_client.py``) and
PORT is the ROS_DOMAIN_ID.

Scenarios: read (measured_cp and operating_state), servo_cp (stream a pose for a while, report
where measured_cp ended and the constraints' violation), bad (commands the bridge must refuse:
what error said, where the tool ended).
"""

import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))
from app.tools.crtk_ros2_client import Client, main, ready, where, xyzw  # noqa: E402

if os.environ.get("VFI_TEST_RMW") == "dds":
    from app.tools.crtk_dds_client import Client  # noqa: E402, F811


def scenario_read(c: Client, args: dict) -> dict:
    ready(c)
    m = c.latest["measured_cp"]
    return {"frame": m.header.frame_id, "position": where(m), "xyzw": xyzw(m),
            "state": c.latest["operating_state"].state, "stamp": m.header.stamp.sec + m.header.stamp.nanosec * 1e-9}


def scenario_servo_cp(c: Client, args: dict) -> dict:
    ready(c)
    c.sub("/vfi_teleop/constraints", "vfi_teleop_msgs/msg/Constraints")
    c.wait(lambda: "/vfi_teleop/constraints" in c.latest, 30, "no constraints")
    start = c.latest["measured_cp"]
    p0, q0 = where(start), xyzw(start)
    goal = [p0[i] + args["offset"][i] for i in range(3)]
    end = time.monotonic() + args.get("seconds", 3.0)
    while time.monotonic() < end:  # a script's servo_cp stream: the goal, at ~100 Hz
        c.pubs["servo_cp"].publish(**c.pose(goal, q0))
        time.sleep(0.01)
    time.sleep(0.5)
    cs = c.latest["/vfi_teleop/constraints"].constraints
    return {"start": p0, "goal": goal, "end": where(c.latest["measured_cp"]), "errors": c.errors,
            "violation": max(x.violation for x in cs), "constraints": len(cs)}


def scenario_bad(c: Client, args: dict) -> dict:
    ready(c)
    p0, q0 = where(c.latest["measured_cp"]), xyzw(c.latest["measured_cp"])
    sent = {"nan": lambda: c.pubs["servo_cp"].publish(**c.pose([math.nan, p0[1], p0[2]], q0)),
            "quaternion": lambda: c.pubs["servo_cp"].publish(**c.pose(p0, [0.0, 0.0, 0.0, 2.0])),
            "frame": lambda: c.pubs["servo_cp"].publish(**c.pose(p0, q0, frame="camera")),
            "joints": lambda: c.pubs["servo_jp"].publish(header=c.header(), name=[],
                                                         position=np.array([0.1, 0.2]), velocity=np.zeros(0),
                                                         effort=np.zeros(0)),
            "state": lambda: c.pubs["state_command"].publish(header=c.header(), string="dance")}
    said = {}
    for name, send in sent.items():
        before = len(c.errors)
        send()
        c.wait(lambda: len(c.errors) > before, 30, f"no error for {name}")
        said[name] = c.errors[before]
    time.sleep(0.3)
    return {"said": said, "start": p0, "end": where(c.latest["measured_cp"])}


if __name__ == "__main__":
    main({"read": scenario_read, "servo_cp": scenario_servo_cp, "bad": scenario_bad}, Client)
