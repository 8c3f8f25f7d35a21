"""A ROS 1 peer for the remote-session tests, in a process of its own (rospy: one node a process).

It plays the operator's MTML (``/MTML/measured_cp`` streamed at 200 Hz, ``gripper/measured_js``, the
clutch pedal, ``operator_present``), sends the arm's state commands, and watches what reaches the arm
(``/PSM1/servo_jp``, ``/PSM1/measured_js``, ``/PSM1/measured_cp``, ``/MTML/body/servo_cf``). The test
drives it with one JSON object a line on stdin and reads one JSON line back:

    {"op": "pose", "position": [x, y, z]}        the master's position from now on (m; wxyz identity)
    {"op": "pedal", "topic": "clutch" | "operator_present", "pressed": true}
    {"op": "state", "command": "disable"}        on /PSM1/state_command
    {"op": "get"}                                what was seen (counts, the last values and stamps)

Run as ``python -m tests.app.bridge.remote.ros_peer`` with ROS_MASTER_URI set.
"""

from __future__ import annotations

import json
import sys
import threading
import time

from app.bridge.debian import import_rospy

rospy = import_rospy()  # Debian's rospy and this project's crtk_msgs on the path

from crtk_msgs.msg import OperatingState, StringStamped  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from sensor_msgs.msg import JointState, Joy  # noqa: E402

ARM, MASTER = "/PSM1", "/MTML"
TOPICS = {"clutch": "/footpedals/clutch", "operator_present": "/console/operator_present"}


class Peer:
    def __init__(self):
        rospy.init_node("remote_session_peer", anonymous=True, disable_signals=True)
        self.lock = threading.Lock()
        self.position = [0.0, 0.0, 0.0]
        self.seen = {"servo_jp": 0, "servo_jp_last": None, "servo_jp_stamp": None, "measured_js": None,
                     "measured_js_stamp": None, "measured_js_received": None, "measured_cp": None, "servo_cf": None,
                     "operating_state": None}
        self.pose = rospy.Publisher(MASTER + "/measured_cp", PoseStamped, queue_size=10)
        self.gripper = rospy.Publisher(MASTER + "/gripper/measured_js", JointState, queue_size=10)
        self.pedals = {k: rospy.Publisher(t, Joy, queue_size=10, latch=True) for k, t in TOPICS.items()}
        self.state = rospy.Publisher(ARM + "/state_command", StringStamped, queue_size=10)
        rospy.Subscriber(ARM + "/servo_jp", JointState, self._servo, queue_size=100)
        rospy.Subscriber(ARM + "/measured_js", JointState, self._js, queue_size=10)
        rospy.Subscriber(ARM + "/measured_cp", PoseStamped, self._cp, queue_size=10)
        rospy.Subscriber(ARM + "/operating_state", OperatingState, self._op, queue_size=10)
        rospy.Subscriber(MASTER + "/body/servo_cf", WrenchStamped, self._cf, queue_size=10)
        threading.Thread(target=self._stream, daemon=True).start()

    def _servo(self, m):
        with self.lock:
            self.seen["servo_jp"] += 1
            self.seen["servo_jp_last"], self.seen["servo_jp_stamp"] = list(m.position), m.header.stamp.to_sec()

    def _js(self, m):
        with self.lock:
            self.seen["measured_js"], self.seen["measured_js_stamp"] = list(m.position), m.header.stamp.to_sec()
            self.seen["measured_js_received"] = time.time()  # when a subscriber got it, as the link did

    def _cp(self, m):
        p = m.pose.position
        with self.lock:
            self.seen["measured_cp"] = [p.x, p.y, p.z]

    def _op(self, m):
        with self.lock:
            self.seen["operating_state"] = m.state

    def _cf(self, m):
        f = m.wrench.force
        with self.lock:
            self.seen["servo_cf"] = [f.x, f.y, f.z]

    def _stream(self):
        rate = rospy.Rate(200)
        while not rospy.is_shutdown():
            msg = PoseStamped()
            msg.header.stamp = rospy.Time.now()
            with self.lock:
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = self.position
            msg.pose.orientation.w = 1.0
            self.pose.publish(msg)
            self.gripper.publish(JointState(position=[0.4]))
            rate.sleep()

    def handle(self, cmd: dict) -> dict:
        op = cmd["op"]
        if op == "pose":
            with self.lock:
                self.position = [float(x) for x in cmd["position"]]
        elif op == "pedal":
            self.pedals[cmd["topic"]].publish(Joy(buttons=[1 if cmd["pressed"] else 0]))
        elif op == "state":
            msg = StringStamped(string=cmd["command"])
            msg.header.stamp = rospy.Time.now()
            self.state.publish(msg)
        with self.lock:
            return {**self.seen, "now": rospy.Time.now().to_sec(),
                    "connected": {"pose": self.pose.get_num_connections(), "state": self.state.get_num_connections(),
                                  **{k: p.get_num_connections() for k, p in self.pedals.items()}}}


def main() -> None:
    peer = Peer()
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        print(json.dumps(peer.handle(json.loads(line))), flush=True)


if __name__ == "__main__":
    main()
