"""A ROS 2 client of the bridge written with zenoh-ros2-sdk (an implementation of rmw_zenoh's wire
format independent of ours: its own key expressions, tokens, type hashes, CDR through rosbags),
given the bridge's .msg folder (``app/bridge/ros2_pkg``) so it clones nothing. One process per
run, as the SDK keeps one zenoh session per process; it prints one JSON object of what it saw.

    python ros2_client.py SCENARIO PORT NAMESPACE [ARGS as JSON]

Scenarios: read (measured_cp and operating_state), servo_cp (stream a pose for a while, report
where measured_cp ended), bad (commands the bridge must refuse: what error said), stream (the
benchmark: servo_cp at a rate, latency to the measured_cp of the same pose).
"""

import json
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np

MSGS = str(Path(__file__).resolve().parents[3] / "app" / "bridge" / "ros2_pkg")


class Client:
    def __init__(self, port: int, ns: str):
        from zenoh_ros2_sdk import get_registry

        get_registry(MSGS)  # the registry reads this folder and never clones
        self.port, self.ns = port, ns
        self.latest, self.count, self.errors, self.subs, self.pubs = {}, {}, [], [], {}
        self.event = threading.Event()

    def sub(self, topic: str, msg_type: str, cb=None):
        from zenoh_ros2_sdk import ROS2Subscriber

        def keep(msg, topic=topic):
            self.latest[topic] = msg
            self.count[topic] = self.count.get(topic, 0) + 1
            if cb:
                cb(msg)
            self.event.set()
        name = topic if topic.startswith("/") else f"/{self.ns}/{topic}"
        self.subs.append(ROS2Subscriber(name, msg_type, keep, router_port=self.port,
                                        node_name="vfi_test_client"))

    def pub(self, topic: str, msg_type: str):
        from zenoh_ros2_sdk import ROS2Publisher

        self.pubs[topic] = ROS2Publisher(f"/{self.ns}/{topic}", msg_type, router_port=self.port,
                                         node_name="vfi_test_client")
        return self.pubs[topic]

    def wait(self, check, timeout: float, what: str):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = check()
            if value:
                return value
            time.sleep(0.01)
        raise TimeoutError(what)

    def types(self):
        return self.pubs[next(iter(self.pubs))].session_mgr.store.types

    def pose(self, p, xyzw, frame="world"):
        t = self.types()
        now = time.time_ns()
        header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=now // 10**9,
                                                                                  nanosec=now % 10**9),
                                          frame_id=frame)
        pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                           orientation=t["geometry_msgs/msg/Quaternion"](x=xyzw[0], y=xyzw[1],
                                                                                         z=xyzw[2], w=xyzw[3]))
        return {"header": header, "pose": pose}

    def header(self):
        t = self.types()
        return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")


def where(msg) -> list:
    p = msg.pose.position
    return [p.x, p.y, p.z]


def xyzw(msg) -> list:
    o = msg.pose.orientation
    return [o.x, o.y, o.z, o.w]


def ready(c: Client, timeout: float = 60.0, on_pose=None):
    """measured_cp and operating_state flow, and the bridge has heard our publishers (an enable
    said twice: the first may come before the bridge's subscription learnt of ours)."""
    c.sub("measured_cp", "geometry_msgs/msg/PoseStamped", on_pose)
    c.sub("operating_state", "crtk_msgs/msg/OperatingState")
    c.sub("error", "std_msgs/msg/String", lambda m: c.errors.append(m.data))
    c.pub("servo_cp", "geometry_msgs/msg/PoseStamped")
    c.pub("servo_jp", "sensor_msgs/msg/JointState")
    c.pub("state_command", "crtk_msgs/msg/StringStamped")
    c.wait(lambda: "measured_cp" in c.latest, timeout, "no measured_cp")

    def enabled():
        c.pubs["state_command"].publish(header=c.header(), string="enable")
        time.sleep(0.2)
        return c.latest.get("operating_state") is not None and c.latest["operating_state"].state == "ENABLED"
    c.wait(enabled, timeout, "the robot did not become ENABLED")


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


def scenario_stream(c: Client, args: dict) -> dict:
    """servo_cp at ``rate`` Hz for ``seconds``: a small circle; per command, the time until a
    measured_cp at that pose (1e-6 m) came back; the rates measured_js, measured_cp arrived at."""
    sent_at: dict = {}
    lat: list = []

    def seen(msg):
        key = tuple(round(v, 6) for v in where(msg))
        t0 = sent_at.pop(key, None)
        if t0 is not None:
            lat.append(time.monotonic() - t0)
    ready(c, on_pose=seen)
    c.sub("measured_js", "sensor_msgs/msg/JointState")
    p0, q0 = where(c.latest["measured_cp"]), xyzw(c.latest["measured_cp"])
    rate, seconds = args["rate"], args["seconds"]
    c.count.clear()
    t_start = time.monotonic()
    n = 0
    while (now := time.monotonic()) < t_start + seconds:
        a = 2 * math.pi * n / rate
        goal = [round(p0[0] + 0.002 * math.cos(a) - 0.002, 6), round(p0[1] + 0.002 * math.sin(a), 6), round(p0[2], 6)]
        sent_at[tuple(goal)] = time.monotonic()
        c.pubs["servo_cp"].publish(**c.pose(goal, q0))
        n += 1
        time.sleep(max(0.0, t_start + n / rate - time.monotonic()))
    elapsed = now - t_start
    time.sleep(0.5)
    return {"sent": n, "seen": len(lat), "to_measured_s": lat,
            "rates_hz": {k: c.count.get(k, 0) / elapsed for k in ("measured_js", "measured_cp")}}


def main() -> None:
    scenario, port, ns = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    args = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
    c = Client(port, ns)
    try:
        out = globals()[f"scenario_{scenario}"](c, args)
    except Exception as exc:  # noqa: BLE001 - the test reports it
        out = {"failed": f"{type(exc).__name__}: {exc}", "errors": c.errors}
    print(json.dumps(out), flush=True)
    import os

    os._exit(0)  # the SDK's session threads: do not wait for them


if __name__ == "__main__":
    main()
