"""A zenoh-ros2-sdk subscriber for the remote-link tests: what a ROS 2 node would read of a master's force.

    python ros2_listen.py listen PORT NAMESPACE '{"seconds": 5}'

Subscribes ``<ns>/body/servo_cf`` and ``<ns>/body/set_cf_orientation_absolute`` (the SDK's own key
expressions, tokens and CDR, independent of the link's), prints ``ready`` once subscribed, and after
``seconds`` one JSON object: every force received (N) and every orientation-absolute flag.
"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[4]))
from app.tools.crtk_ros2_client import Client, main  # noqa: E402


def scenario_listen(c: Client, args: dict) -> dict:
    forces, absolute = [], []
    c.sub("body/servo_cf", "geometry_msgs/msg/WrenchStamped",
          lambda m: forces.append([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]))
    c.sub("body/set_cf_orientation_absolute", "std_msgs/msg/Bool", lambda m: absolute.append(bool(m.data)))
    print("ready", flush=True)
    time.sleep(args.get("seconds", 5.0))
    return {"forces": list(forces), "absolute": list(absolute)}


if __name__ == "__main__":
    main({"listen": scenario_listen})
