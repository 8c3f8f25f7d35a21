"""A ROS 1 client of the bridge that opens what jhu-dvrk/dvrk_python's constructors open, run by
Debian's /usr/bin/python3: ``dvrk.psm('PSM1')``, ``dvrk.console()``, ``dvrk.teleop_psm('MTML_PSM1')``,
``dvrk.system()``. It is not that package (on no registry): ``CONNECTIONS`` is this test's own
list, written from reading its code (``src/dvrk/arm.py``, ``psm.py``, ``console.py``,
``teleop_psm.py``, ``system.py``, and crtk_python_client's ``src/crtk/utils.py`` for each
``add_*``), independent of ``app/bridge/contract.py``. Prints one JSON object of what it saw.

    /usr/bin/python3 dvrk_client.py SCENARIO [ARGS as JSON]

Scenarios: connect (check_connections of every object, services waited for, MD5 sums of the
types), latched (a late subscriber of the latched topics), arm (FK, IK, jacobian, servo_jr, hold,
the refusals on warning, trajectory_j ratio), teleop (a pair's scale, locks, state; the console).
"""

import json
import sys
import time

import rospy
from crtk_msgs.msg import OperatingState, StringStamped
from crtk_msgs.srv import QueryForwardKinematics, QueryInverseKinematics
from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped, WrenchStamped
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Bool, Empty, Float64, Float64MultiArray, String

T = {"OperatingState": OperatingState, "StringStamped": StringStamped, "JointState": JointState,
     "PoseStamped": PoseStamped, "TwistStamped": TwistStamped, "WrenchStamped": WrenchStamped, "Empty": Empty,
     "Bool": Bool, "Float64": Float64, "Float64MultiArray": Float64MultiArray, "String": String, "Joy": Joy,
     "QuaternionStamped": QuaternionStamped, "QueryForwardKinematics": QueryForwardKinematics,
     "QueryInverseKinematics": QueryInverseKinematics}

from dvrk_connections import CONNECTIONS  # noqa: E402 - this script's folder is on its path


def full(ns, topic):
    return f"/{ns}/{topic}"


class Obj:
    """The publishers, subscribers and service proxies of one dvrk_python object."""

    def __init__(self, ns, what):
        self.ns, self.latest, self.pubs, self.subs, self.srvs = ns, {}, {}, {}, {}
        for topic, type_, way in CONNECTIONS[what]:
            name = full(ns, topic)
            if way == "sub":
                self.subs[topic] = rospy.Subscriber(name, T[type_], lambda m, t=topic: self.latest.__setitem__(t, m),
                                                    queue_size=10)
            elif way == "pub":
                self.pubs[topic] = rospy.Publisher(name, T[type_], queue_size=10)
            else:
                self.srvs[topic] = rospy.ServiceProxy(name, T[type_])

    def unconnected(self, timeout):
        end = time.time() + timeout
        while time.time() < end:
            missing = [x.name for x in list(self.pubs.values()) + list(self.subs.values())
                       if x.get_num_connections() == 0]
            if not missing:
                break
            time.sleep(0.02)
        for name in self.srvs:
            try:
                rospy.wait_for_service(full(self.ns, name), max(0.1, end - time.time()))
            except rospy.ROSException:
                missing.append(full(self.ns, name))
        return missing

    def wait(self, topic, test=lambda m: True, timeout=5.0):
        end = time.time() + timeout
        while time.time() < end:
            m = self.latest.get(topic)
            if m is not None and test(m):
                return m
            time.sleep(0.01)
        raise TimeoutError(f"{self.ns}/{topic}: nothing matching in {timeout} s (last: {self.latest.get(topic)})")


def connect(args):
    objs = [Obj(ns, what) for ns, what in args["objects"]]
    missing = [m for o in objs for m in o.unconnected(args.get("timeout", 20.0))]
    md5 = {name: cls._md5sum for name, cls in T.items()}
    return {"unconnected": missing, "md5": md5, "genmsg": genmsg_md5(args["srv_folder"])}


def genmsg_md5(folder):
    """The services' MD5 sums as genmsg (Debian's, what catkin builds with) computes them from the .srv files."""
    import genmsg
    import genmsg.gentools
    import genmsg.msg_loader
    import geometry_msgs.msg

    ctx = genmsg.MsgContext.create_default()
    for short in ("Point", "Quaternion", "Pose"):
        text = getattr(geometry_msgs.msg, short)._full_text.split("=" * 80)[0]
        genmsg.msg_loader.load_msg_from_string(ctx, text, f"geometry_msgs/{short}")
    out = {}
    for name in ("QueryForwardKinematics", "QueryInverseKinematics"):
        with open(f"{folder}/{name}.srv") as f:
            spec = genmsg.msg_loader.load_srv_from_string(ctx, f.read(), f"crtk_msgs/{name}")
        out[name] = genmsg.gentools.compute_md5(ctx, spec)
    return out


def latched(args):
    """Subscribe late (the bridge has been up for a while) to each topic, once; what came within 5 s."""
    got = {}
    for topic, type_ in args["topics"]:
        box = []
        sub = rospy.Subscriber(topic, T[type_], box.append)
        end = time.time() + 5.0
        while not box and time.time() < end:
            time.sleep(0.01)
        got[topic] = str(getattr(box[0], "data", getattr(box[0], "state", box[0]))) if box else None
        sub.unregister()
    return {"got": got}


def joints(q, effort=None):
    m = JointState()
    m.header.stamp = rospy.Time.now()
    m.position = list(q)
    m.effort = list(effort or [])
    return m


def _pose(p):
    return [p.position.x, p.position.y, p.position.z], [p.orientation.w, p.orientation.x, p.orientation.y,
                                                          p.orientation.z]


def arm(args):
    d = Obj(args["ns"], "psm")
    warnings, errors = [], []
    rospy.Subscriber(full(args["ns"], "warning"), String, lambda m: warnings.append(m.data))
    rospy.Subscriber(full(args["ns"], "error"), String, lambda m: errors.append(m.data))
    assert not d.unconnected(20.0)
    time.sleep(0.5)
    q = list(d.wait("measured_js").position)
    fk = d.srvs["forward_kinematics"](jp=q)
    bad_fk = d.srvs["forward_kinematics"](jp=q[:2])
    local = d.srvs["local/forward_kinematics"](jp=q)
    h = 1e-6
    fd = []  # finite differences of FK: the jacobian's translation block, column by column
    for i in range(len(q)):
        qi = list(q)
        qi[i] += h
        p = _pose(d.srvs["forward_kinematics"](jp=qi).cp)[0]
        fd.append([(a - b) / h for a, b in zip(p, _pose(fk.cp)[0])])
    goal_q = [x + 0.02 for x in q]
    goal = d.srvs["forward_kinematics"](jp=goal_q).cp
    ik = d.srvs["inverse_kinematics"](jp=q, cp=goal)
    far = d.srvs["forward_kinematics"](jp=q).cp
    far.position.x += 10.0
    ik_far = d.srvs["inverse_kinematics"](jp=q, cp=far)
    out = {"q": q, "fk": _pose(fk.cp), "fk_result": fk.result, "bad_fk": [bad_fk.result, bad_fk.message],
           "local_fk": _pose(local.cp), "measured_cp": _pose(d.wait("measured_cp").pose),
           "local_measured_cp": _pose(d.wait("local/measured_cp").pose), "fd_columns": fd,
           "jacobian": list(d.wait("spatial/jacobian").data),
           "jacobian_dims": [x.size for x in d.latest["spatial/jacobian"].layout.dim],
           "ik": [list(ik.jp), ik.result, ik.message], "ik_goal": _pose(goal),
           "ik_far": [list(ik_far.jp), ik_far.result, ik_far.message],
           "ik_check": _pose(d.srvs["forward_kinematics"](jp=list(ik.jp)).cp) if ik.result else None}
    # refused on warning, nothing moves
    d.pubs["free"].publish(Empty())
    d.pubs["servo_jf"].publish(joints([], [0.1] * len(q)))
    w = WrenchStamped()
    d.pubs["spatial/servo_cf"].publish(w)
    time.sleep(1.0)
    out["after_refusals"] = list(d.wait("measured_js").position)
    # servo_jr: relative to the setpoint
    step = [0.0] * len(q)
    step[0] = 0.01
    d.pubs["servo_jr"].publish(joints(step))
    time.sleep(1.0)
    out["after_servo_jr"] = list(d.wait("measured_js").position)
    d.pubs["servo_jr"].publish(joints([0.0]))  # the wrong length: refused on error
    d.pubs["hold"].publish(Empty())
    time.sleep(1.0)
    out["after_hold"] = list(d.wait("measured_js").position)
    d.pubs["trajectory_j/set_ratio"].publish(Float64(0.5))
    out["ratio"] = d.wait("trajectory_j/ratio", lambda m: m.data == 0.5).data
    d.pubs["trajectory_j/set_ratio"].publish(Float64(2.0))
    time.sleep(0.5)
    out["measured_cv"] = [d.latest["measured_cv"].twist.linear.x, d.latest["measured_cv"].header.frame_id]
    f = d.wait("body/measured_cf").wrench
    out["measured_cf"] = [f.force.x, f.force.y, f.force.z, f.torque.x, f.torque.y, f.torque.z]
    out["warnings"], out["errors"] = warnings, errors
    return out


def teleop(args):
    pair, console = Obj(args["pair"], "teleop_psm"), Obj("console", "console")
    extra = {}
    for topic, type_ in (("current_state", String), ("following", Bool), ("rotation_locked", Joy)):
        rospy.Subscriber(full(args["pair"], topic), type_, lambda m, t=topic: extra.__setitem__(t, m))
    errors = []
    rospy.Subscriber("/PSM1/error", String, lambda m: errors.append(m.data))
    rospy.Subscriber("/PSM1/warning", String, lambda m: errors.append(m.data))
    lock = rospy.Publisher(full(args["pair"], "lock_rotation"), Bool, queue_size=1, latch=True)
    lock.publish(Bool(True))  # latched: the bridge gets it when it connects
    assert not pair.unconnected(20.0) and not console.unconnected(20.0)
    pair.pubs["set_scale"].publish(Float64(0.25))
    out = {"scale": pair.wait("scale", lambda m: m.data == 0.25).data,
           "console_scale": console.wait("teleop/scale", lambda m: m.data == 0.25).data}
    end = time.time() + 5
    while time.time() < end and not (extra.get("rotation_locked") and extra["rotation_locked"].buttons == (1,)):
        time.sleep(0.01)
    out["rotation_locked"] = list(extra["rotation_locked"].buttons) if "rotation_locked" in extra else None
    pair.pubs["state_command"].publish(StringStamped(string="disable"))
    end = time.time() + 5
    while time.time() < end and (getattr(extra.get("current_state"), "data", None) != "DISABLED"
                                 or getattr(extra.get("following"), "data", None) is not False):
        time.sleep(0.01)  # two topics: their messages of one change arrive in either order
    out["current_state"] = extra["current_state"].data if "current_state" in extra else None
    out["following"] = extra["following"].data if "following" in extra else None
    console.pubs["teleop/unselect"].publish(String(args["pair"]))
    out["unselected"] = console.wait("teleop/unselected", lambda m: m.data == args["pair"]).data
    out["errors"] = errors
    return out


def main():
    scenario = sys.argv[1]
    args = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
    rospy.init_node(f"dvrk_client_{scenario}", anonymous=True, disable_signals=True)
    try:
        out = {"connect": connect, "latched": latched, "arm": arm, "teleop": teleop}[scenario](args)
    except Exception as exc:  # noqa: BLE001 - said to the test, which fails with it
        out = {"failed": f"{type(exc).__name__}: {exc}"}
    print(json.dumps(out), flush=True)
    rospy.signal_shutdown("done")


if __name__ == "__main__":
    main()
