"""A ROS 1 client of the bridge, run by Debian's /usr/bin/python3 as crtk_python_client runs:
the same topics, types, calls and waits (check_connections: every topic has its peer;
move_cp(...).wait(): a busy operating_state stamped after the command, then an idle one).
It is not that client (which is on no package registry): it does what that client does, with
rospy alone, and prints one JSON object of what it saw.

    /usr/bin/python3 ros1_client.py SCENARIO NAMESPACE [ARGS as JSON]

Scenarios: servo_cp, move_cp, servo_jp (the client's three examples, shortened), bad (refused
inputs), hold (servo_cp stops mid-motion), mtm (a dVRK console: MTM pose, pedals, servo_cf),
stream (the benchmark: servo_cp at a rate, latencies), connect (check_connections only).
"""

import json
import math
import sys
import threading
import time

import rospy
from crtk_msgs.msg import OperatingState, StringStamped
from geometry_msgs.msg import PoseStamped, WrenchStamped
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Bool, String


class Device:
    """The topics of one CRTK namespace that a scenario opens (as crtk.utils adds them)."""

    def __init__(self, ns):
        self.ns = ns.strip("/")
        self.pubs, self.subs = [], []
        self.latest, self.received = {}, {}
        self.errors, self.status, self.states = [], [], []
        self.last_busy = rospy.Time()
        self.event = threading.Event()

    def sub(self, topic, kind, cb=None):
        def keep(msg, topic=topic):
            self.latest[topic] = msg
            self.received[topic] = self.received.get(topic, 0) + 1
            if cb:
                cb(msg)
        self.subs.append(rospy.Subscriber(f"/{self.ns}/{topic}", kind, keep, queue_size=10, tcp_nodelay=True))

    def pub(self, topic, kind, latch=False):
        p = rospy.Publisher(f"/{self.ns}/{topic}", kind, queue_size=10, latch=latch)
        self.pubs.append(p)
        return p

    def add_operating_state(self):
        def cb(msg):
            if msg.is_busy and rospy.Time.now() > self.last_busy:
                self.last_busy = rospy.Time.now()
            self.states.append((msg.header.stamp.to_sec(), msg.state, msg.is_busy))
            self.event.set()
        self.sub("operating_state", OperatingState, cb)
        self.state_command = self.pub("state_command", StringStamped, latch=True)

    def add_errors(self):
        self.sub("error", String, lambda m: self.errors.append(m.data))
        self.sub("status", String, lambda m: self.status.append(m.data))

    def check_connections(self, timeout=5.0):
        """crtk.ral.check_connections: every publisher and subscriber connected to a peer."""
        end = time.time() + timeout
        while time.time() < end:
            if all(x.get_num_connections() > 0 for x in self.pubs + self.subs):
                return
            time.sleep(0.01)
        missing = [x.name for x in self.pubs + self.subs if x.get_num_connections() == 0]
        raise TimeoutError(f"not connected: {missing}")

    def wait_for(self, topic, timeout=2.0):
        end = time.time() + timeout
        while topic not in self.latest:
            if time.time() > end:
                raise TimeoutError(f"no {topic}")
            time.sleep(0.005)
        return self.latest[topic]

    def wait(self, check, timeout):
        """Poll ``check`` until true (True) or ``timeout`` s pass (False)."""
        end = time.time() + timeout
        while not check():
            if time.time() > end:
                return False
            time.sleep(0.005)
        return True

    def wait_move(self, start, timeout=30.0):
        """crtk's wait_move_handle.wait(): busy after ``start``, then not busy."""
        end = time.time() + timeout
        while time.time() < end:
            last = self.latest.get("operating_state")
            if self.last_busy > start and last is not None and not last.is_busy and last.header.stamp > start:
                return True
            self.event.clear()
            self.event.wait(0.05)
        return False


def pose(msg):
    p, o = msg.pose.position, msg.pose.orientation
    return [p.x, p.y, p.z], [o.w, o.x, o.y, o.z]


def pose_msg(p, wxyz, frame=""):
    m = PoseStamped()
    m.header.stamp = rospy.Time.now()
    m.header.frame_id = frame
    m.pose.position.x, m.pose.position.y, m.pose.position.z = p
    m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z = wxyz
    return m


def joints_msg(q):
    m = JointState()
    m.header.stamp = rospy.Time.now()
    m.position = list(q)
    return m


def servo_cp(d, args):
    """crtk_servo_cp_example: a cosine of 2 * amplitude in x and y, at rate Hz."""
    d.sub("setpoint_cp", PoseStamped)
    d.sub("measured_cp", PoseStamped)
    servo = d.pub("servo_cp", PoseStamped)
    d.check_connections()
    start, r = pose(d.wait_for("setpoint_cp"))
    d.wait_for("measured_cp")  # its connection may come a little after setpoint_cp's
    amp, n, rate = args.get("amplitude", 0.01), args.get("samples", 400), rospy.Rate(args.get("rate", 200))
    path = []
    for i in range(n):
        c = 1.0 - math.cos(i * 2 * math.pi / n)
        goal = [start[0] + amp * c, start[1] + amp * c, start[2]]
        servo.publish(pose_msg(goal, r))
        if i % 20 == 0:
            path.append((goal, pose(d.latest["measured_cp"])[0]))
        if i == n // 2:
            mid = goal
        rate.sleep()
    time.sleep(0.5)
    return {"start": start, "mid": mid, "path": path, "end": pose(d.latest["measured_cp"])[0],
            "setpoint_end": pose(d.latest["setpoint_cp"])[0]}


def move_cp(d, args):
    """crtk_move_cp_example: +amp in x and y, then -amp, then back, each waited for."""
    d.add_operating_state()
    d.sub("setpoint_cp", PoseStamped)
    d.sub("measured_cp", PoseStamped)
    move = d.pub("move_cp", PoseStamped)
    d.check_connections()
    start, r = pose(d.wait_for("setpoint_cp"))
    amp = args.get("amplitude", 0.01)
    out = []
    for k in (1.0, -1.0, 0.0):
        goal = [start[0] + k * amp, start[1] + k * amp, start[2]]
        t0 = rospy.Time.now()
        move.publish(pose_msg(goal, r))
        done = d.wait_move(t0)
        idle = d.latest["operating_state"].header.stamp
        # the setpoint of the period that said idle (the bridge stamps both alike; ROS 1 orders no two topics)
        d.wait(lambda: d.latest["setpoint_cp"].header.stamp >= idle, 5.0)
        out.append({"goal": goal, "waited": done, "s": (rospy.Time.now() - t0).to_sec(),
                    "setpoint": pose(d.latest["setpoint_cp"])[0], "measured": pose(d.latest["measured_cp"])[0],
                    "busy_after_command": any(s > t0.to_sec() and b for s, _, b in d.states)})
    return {"start": start, "moves": out}


def servo_jp(d, args):
    """crtk_servo_jp_example: a sine of +-amplitude on the first two joints."""
    d.sub("setpoint_js", JointState)
    d.sub("measured_js", JointState)
    servo = d.pub("servo_jp", JointState)
    d.check_connections()
    start = list(d.wait_for("setpoint_js").position)
    amp, n, rate = args.get("amplitude", math.radians(10)), args.get("samples", 400), rospy.Rate(200)
    peak = None
    for i in range(n):
        a = amp * math.sin(2 * math.pi * i / n)
        goal = list(start)
        goal[0] += a
        goal[1] += a
        servo.publish(joints_msg(goal))
        if i == n // 4:
            peak = goal
            time.sleep(0.6)
            peak_measured = list(d.latest["measured_js"].position)
        rate.sleep()
    time.sleep(0.5)
    return {"start": start, "peak": peak, "peak_measured": peak_measured,
            "end": list(d.latest["measured_js"].position)}


def bad(d, args):
    """Refused inputs: each should say why on error, and nothing moves."""
    d.add_errors()
    d.add_operating_state()
    d.sub("measured_cp", PoseStamped)
    d.sub("measured_js", JointState)
    servo = d.pub("servo_cp", PoseStamped)
    move = d.pub("move_cp", PoseStamped)
    jp = d.pub("servo_jp", JointState)
    d.check_connections()
    p0, r0 = pose(d.wait_for("measured_cp"))
    q0 = list(d.wait_for("measured_js").position)
    cases = [("nan", lambda: servo.publish(pose_msg([float("nan"), p0[1], p0[2]], r0))),
             ("non_unit", lambda: move.publish(pose_msg(p0, [0.9, 0.1, 0.0, 0.0]))),
             ("frame", lambda: servo.publish(pose_msg([p0[0] + 0.01, p0[1], p0[2]], r0, "camera"))),
             ("length", lambda: jp.publish(joints_msg(q0[:3]))),
             ("state", lambda: d.state_command.publish(StringStamped(string="dance")))]
    said = {}
    for name, send in cases:
        n = len(d.errors)
        send()
        end = time.time() + 3.0
        while len(d.errors) == n and time.time() < end:
            time.sleep(0.01)
        said[name] = d.errors[n] if len(d.errors) > n else None
    time.sleep(0.3)
    return {"errors": said, "moved_m": max(abs(a - b) for a, b in zip(pose(d.latest["measured_cp"])[0], p0)),
            "joints_moved": max(abs(a - b) for a, b in zip(d.latest["measured_js"].position, q0)),
            "state": d.latest["operating_state"].state}


def hold(d, args):
    """servo_cp toward a goal 2 cm away, stopped half way: where the tip is then and 1 s later."""
    d.sub("measured_cp", PoseStamped)
    servo = d.pub("servo_cp", PoseStamped)
    d.check_connections()
    p0, r0 = pose(d.wait_for("measured_cp"))
    rate = rospy.Rate(200)
    for i in range(100):  # 0.5 s of a 1 s ramp
        servo.publish(pose_msg([p0[0] + 0.02 * i / 200, p0[1], p0[2]], r0))
        rate.sleep()
    last = [p0[0] + 0.02 * 99 / 200, p0[1], p0[2]]
    time.sleep(0.5)
    a = pose(d.latest["measured_cp"])[0]
    time.sleep(1.0)
    b = pose(d.latest["measured_cp"])[0]
    return {"last_command": last, "after_0_5s": a, "after_1_5s": b}


def mtm(d, args):
    """A dVRK console: the MTM's measured_cp, the COAG pedal (operator present) and the
    clutch; the force comes back on servo_cf."""
    robot = Device(args["robot"])
    robot.sub("measured_cp", PoseStamped)
    d.sub("servo_cf", WrenchStamped)
    cp = d.pub("measured_cp", PoseStamped)
    grip = d.pub("gripper/measured_js", JointState)
    coag = rospy.Publisher("/footpedals/coag", Joy, queue_size=10, latch=True)
    clutch = rospy.Publisher("/footpedals/clutch", Joy, queue_size=10, latch=True)
    teleop = rospy.Publisher("/console/teleop/enable", Bool, queue_size=10, latch=True)
    d.pubs += [coag, clutch, teleop]
    d.check_connections()
    robot.check_connections()
    p0, r0 = args["start"], args.get("wxyz", [1.0, 0.0, 0.0, 0.0])
    rate = rospy.Rate(200)

    def stream(p, seconds, jaw=None):
        for _ in range(int(seconds * 200)):
            cp.publish(pose_msg(p, r0, "MTML_base"))
            if jaw is not None:
                grip.publish(joints_msg([jaw]))
            rate.sleep()

    out = {}
    teleop.publish(Bool(data=True))
    coag.publish(Joy(buttons=[0]))  # no operator yet: the hand goes where it is, nothing moves
    stream(p0, 0.5)
    coag.publish(Joy(buttons=[1]))  # present: the mapping engages where the hand is
    stream(p0, 0.5)
    tip0 = pose(robot.wait_for("measured_cp"))[0]
    step = args.get("step", [0.02, 0.0, 0.0])
    stream([a + b for a, b in zip(p0, step)], 1.5, jaw=0.5)
    out["tip_moved"] = [a - b for a, b in zip(pose(robot.latest["measured_cp"])[0], tip0)]
    f = d.latest["servo_cf"].wrench.force
    out["force"] = [f.x, f.y, f.z]
    out["force_frame"] = d.latest["servo_cf"].header.frame_id
    clutch.publish(Joy(buttons=[1]))
    time.sleep(0.3)
    tip1 = pose(robot.latest["measured_cp"])[0]
    stream([a + 2 * b for a, b in zip(p0, step)], 0.5)
    out["clutched_moved"] = max(abs(a - b) for a, b in zip(pose(robot.latest["measured_cp"])[0], tip1))
    clutch.publish(Joy(buttons=[0]))
    coag.publish(Joy(buttons=[0]))
    time.sleep(0.3)
    return out


def stream(d, args):
    """The benchmark: servo_cp at ``rate`` Hz for ``seconds``; for each, when the setpoint_cp
    equal to it came back (and the measured_cp of that same period)."""
    d.sub("setpoint_cp", PoseStamped)
    sent, back = {}, {}

    def on_setpoint(msg):
        key = round(msg.pose.position.x, 12)
        if key in sent and key not in back:
            back[key] = time.perf_counter()
    d.subs.append(rospy.Subscriber(f"/{d.ns}/setpoint_cp", PoseStamped, on_setpoint, queue_size=100,
                                   tcp_nodelay=True))
    servo = d.pub("servo_cp", PoseStamped)
    d.check_connections()
    p0, r0 = pose(d.wait_for("setpoint_cp"))
    rate, seconds = args.get("rate", 500), args.get("seconds", 10)
    period = 1.0 / rate
    t0 = time.perf_counter()
    for i in range(int(rate * seconds)):
        x = round(p0[0] + 0.005 * math.sin(2 * math.pi * 0.5 * i * period), 12)
        sent[x] = time.perf_counter()
        servo.publish(pose_msg([x, p0[1], p0[2]], r0))
        nxt = t0 + (i + 1) * period
        while time.perf_counter() < nxt:
            time.sleep(min(0.0005, max(0.0, nxt - time.perf_counter())))
    time.sleep(0.5)
    lat = sorted(back[k] - sent[k] for k in back)
    return {"sent": len(sent), "seen": len(back), "latency_s": lat,
            "received": d.received.get("setpoint_cp", 0), "elapsed_s": time.perf_counter() - t0}


def listen(d, args):
    """The status and error lines of ``seconds`` s."""
    d.add_errors()
    d.check_connections()
    time.sleep(args.get("seconds", 5.0))
    return {"status": d.status, "errors": d.errors}


def connect(d, args):
    d.sub("measured_cp", PoseStamped)
    d.check_connections(args.get("timeout", 5.0))
    return {"measured_cp": pose(d.wait_for("measured_cp"))[0]}


def main():
    scenario, ns = sys.argv[1], sys.argv[2]
    args = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
    rospy.init_node(f"crtk_{scenario}_client", anonymous=True, disable_signals=True)
    try:
        out = globals()[scenario](Device(ns), args)
    except Exception as exc:  # say it as JSON: the test shows it
        out = {"failed": f"{type(exc).__name__}: {exc}"}
    print(json.dumps(out), flush=True)
    rospy.signal_shutdown("done")


if __name__ == "__main__":
    main()
