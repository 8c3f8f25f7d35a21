"""A ROS 2 client of ``vfi-teleop crtk ros2`` written with zenoh-ros2-sdk (an implementation of
rmw_zenoh's wire format independent of the bridge's: its own key expressions, tokens, type hashes,
CDR through rosbags), given the project's .msg folder (``app/recording/msg``) so it clones
nothing. One process per run, as the SDK keeps one zenoh session per process; it prints one JSON
object of what it saw. The benchmark's client (``bench crtk ros2``) and the tests' (their
scenarios in tests/app/bridge/ros2_client.py).

    python crtk_ros2_client.py stream PORT NAMESPACE '{"rate": 500, "seconds": 10}'
"""
import json
import math
import os
import sys
import threading
import time
from pathlib import Path

MSGS = str(Path(__file__).resolve().parents[1] / "recording" / "msg")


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


def scenario_stream(c: Client, args: dict) -> dict:
    """servo_cp at ``rate`` Hz for ``seconds``: a small spiral, 2 to 4 mm, a turn a second; per
    command, the time until the setpoint_cp equal to it (1e-6 m) came and until the measured_cp
    of that period (the same header stamp) came; the rates measured_js, measured_cp and MTML's
    servo_cf came at."""
    sent: dict = {}
    back: dict = {}  # goal -> (arrival, stamp of the setpoint_cp)
    measured_at: dict = {}  # stamp -> arrival

    def stamp(msg) -> int:
        return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec

    def setpoint(msg):
        key = tuple(round(v, 6) for v in where(msg))
        if key in sent and key not in back:
            back[key] = (time.monotonic(), stamp(msg))
    ready(c, on_pose=lambda msg: measured_at.setdefault(stamp(msg), time.monotonic()))
    c.sub("setpoint_cp", "geometry_msgs/msg/PoseStamped", setpoint)
    c.sub("measured_js", "sensor_msgs/msg/JointState")
    c.sub("/MTML/servo_cf", "geometry_msgs/msg/WrenchStamped")
    c.wait(lambda: "setpoint_cp" in c.latest and "measured_js" in c.latest, 30, "no setpoint_cp")
    p0, q0 = where(c.latest["measured_cp"]), xyzw(c.latest["measured_cp"])
    rate, seconds = args["rate"], args["seconds"]
    c.count.clear()
    t_start = time.monotonic()
    n = 0
    while (now := time.monotonic()) < t_start + seconds:
        a, r = 2 * math.pi * n / rate, 0.002 * (1.0 + n / (rate * seconds))  # a spiral: no goal twice
        goal = (round(p0[0] + r * math.cos(a) - r, 6), round(p0[1] + r * math.sin(a), 6), round(p0[2], 6))
        sent[goal] = time.monotonic()
        c.pubs["servo_cp"].publish(**c.pose(goal, q0))
        n += 1
        time.sleep(max(0.0, t_start + n / rate - time.monotonic()))
    elapsed, counts = now - t_start, dict(c.count)
    time.sleep(0.5)
    return {"sent": n, "seen": len(back), "to_setpoint_s": sorted(back[k][0] - sent[k] for k in back),
            "to_measured_s": sorted(measured_at[back[k][1]] - sent[k] for k in back if back[k][1] in measured_at),
            "rates_hz": {k.rsplit("/", 1)[-1]: counts.get(k, 0) / elapsed
                         for k in ("measured_js", "measured_cp", "/MTML/servo_cf")}}


def main(scenarios: dict, client=Client) -> None:
    """Run ``argv``'s scenario with a ``client`` (this module's on zenoh: PORT is the router's; the DDS
    one's: PORT is the ROS_DOMAIN_ID) and print what it returned as one JSON line."""
    scenario, port, ns = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    args = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
    c = client(port, ns)
    try:
        out = scenarios[scenario](c, args)
    except Exception as exc:  # noqa: BLE001 - the caller reports it
        out = {"failed": f"{type(exc).__name__}: {exc}", "errors": c.errors}
    print(json.dumps(out), flush=True)
    os._exit(0)  # the SDK's session threads: do not wait for them


if __name__ == "__main__":
    main({"stream": scenario_stream})
