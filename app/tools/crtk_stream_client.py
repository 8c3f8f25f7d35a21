"""The benchmark's ROS 1 client, run by Debian's /usr/bin/python3 (it imports nothing of
vfi-teleop): servo_cp streamed at RATE Hz for SECONDS to NS, as a crtk_python_client script
would; for each command, when the setpoint_cp equal to it came back, and when the measured_cp
of that period (the same header stamp) came; how many measured_js, measured_cp (NS) and
servo_cf (MTM) messages arrived a second. Prints one JSON object.

    /usr/bin/python3 crtk_stream_client.py NS MTM RATE SECONDS
"""

import json
import math
import sys
import time

import rospy
from geometry_msgs.msg import PoseStamped, WrenchStamped
from sensor_msgs.msg import JointState


def main():
    ns, mtm, rate, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
    rospy.init_node("crtk_stream_bench", anonymous=True, disable_signals=True)
    sent, back, measured_at = {}, {}, {}
    counts = {"measured_js": 0, "measured_cp": 0, "servo_cf": 0}
    window = [math.inf, -math.inf]

    def counting(name):
        def cb(msg):
            now = time.perf_counter()
            if window[0] <= now <= window[1]:
                counts[name] += 1
            if name == "measured_cp":
                measured_at[msg.header.stamp.to_nsec()] = now
        return cb

    def on_setpoint(msg):
        key = round(msg.pose.position.x, 12)
        if key in sent and key not in back:
            back[key] = (time.perf_counter(), msg.header.stamp.to_nsec())

    latest = {}
    subs = [rospy.Subscriber(f"/{ns}/setpoint_cp", PoseStamped, lambda m: (latest.setdefault("sp", m), on_setpoint(m)),
                             queue_size=1000, tcp_nodelay=True),
            rospy.Subscriber(f"/{ns}/measured_cp", PoseStamped, counting("measured_cp"), queue_size=1000,
                             tcp_nodelay=True),
            rospy.Subscriber(f"/{ns}/measured_js", JointState, counting("measured_js"), queue_size=1000,
                             tcp_nodelay=True),
            rospy.Subscriber(f"/{mtm}/servo_cf", WrenchStamped, counting("servo_cf"), queue_size=1000,
                             tcp_nodelay=True)]
    servo = rospy.Publisher(f"/{ns}/servo_cp", PoseStamped, queue_size=100)
    end = time.time() + 10
    while time.time() < end and not (servo.get_num_connections() and all(s.get_num_connections() for s in subs)
                                     and "sp" in latest):
        time.sleep(0.01)
    p0, o0 = latest["sp"].pose.position, latest["sp"].pose.orientation
    period = 1.0 / rate
    t0 = time.perf_counter()
    window[:] = [t0 + 1.0, t0 + seconds]
    msg = PoseStamped()
    msg.pose.orientation = o0
    for i in range(int(rate * seconds)):
        x = round(p0.x + 0.005 * math.sin(2 * math.pi * 0.5 * i * period) + i * 1e-9, 12)  # each one its own
        msg.header.stamp = rospy.Time.now()
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, p0.y, p0.z
        sent[x] = time.perf_counter()
        servo.publish(msg)
        nxt = t0 + (i + 1) * period
        while time.perf_counter() < nxt:
            time.sleep(min(0.0005, max(0.0, nxt - time.perf_counter())))
    time.sleep(0.5)
    to_setpoint = sorted(back[k][0] - sent[k] for k in back)
    to_measured = sorted(measured_at[back[k][1]] - sent[k] for k in back if back[k][1] in measured_at)
    span = window[1] - window[0]
    print(json.dumps({"sent": len(sent), "seen": len(back), "to_setpoint_s": to_setpoint, "to_measured_s": to_measured,
                      "rates_hz": {k: v / span for k, v in counts.items()}}), flush=True)
    rospy.signal_shutdown("done")


if __name__ == "__main__":
    main()
