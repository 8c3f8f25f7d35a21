"""The ROS 1 transport of the bridge: rospy (Debian's, see ``debian``), the dVRK's message types.

One node (``vfi_teleop`` unless ``--node``), its publishers queued (a slow subscriber never
holds the bridge), its subscribers asking for TCP_NODELAY (a servo_cp arrives when sent).

rospy does not register again with a master that restarted; a watchdog does it here: it asks
the master its pid every WATCH s and, when the master comes back (or another one answers),
registers every publisher and subscriber of the node again, so new clients find the topics
(connections already open between nodes do not need the master and carry on meanwhile).
"""

from __future__ import annotations

import os
import queue
import threading
import time

from .debian import import_rospy
from .transport import drain

WATCH = 0.5  # s between looks at the master
QUEUE = 10


# ---------------------------------------------------------------------------------------- messages in
def _read_pose(msg) -> dict:
    p, o = msg.pose.position, msg.pose.orientation
    return {"frame": msg.header.frame_id, "position": [p.x, p.y, p.z], "wxyz": [o.w, o.x, o.y, o.z],
            "stamp": msg.header.stamp.to_sec()}


def _read_joint_state(msg) -> dict:
    return {"position": list(msg.position), "effort": list(msg.effort)}


def _read_string_stamped(msg) -> dict:
    return {"string": msg.string}


def _read_data(msg) -> dict:
    return {"data": msg.data}


def _read_empty(msg) -> dict:
    return {}


def _read_wrench(msg) -> dict:
    f, t = msg.wrench.force, msg.wrench.torque
    return {"frame": msg.header.frame_id, "force": [f.x, f.y, f.z], "torque": [t.x, t.y, t.z]}


def _read_array(msg) -> dict:
    return {"data": list(msg.data)}


def _read_joy(msg) -> dict:
    return {"buttons": list(msg.buttons)}


READ = {"joint_state": _read_joint_state, "pose": _read_pose, "string_stamped": _read_string_stamped,
        "joy": _read_joy, "bool": _read_data, "float64": _read_data, "float64_array": _read_array, "string": _read_data,
        "empty": _read_empty, "wrench": _read_wrench}
"""Kind -> the function that reads its message into the callback's dict."""


def _pose_dict(p) -> dict:
    return {"position": [p.position.x, p.position.y, p.position.z],
            "wxyz": [p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z]}


def _fk_response(r: dict) -> dict:
    from geometry_msgs.msg import Point, Pose, Quaternion

    w, x, y, z = r["wxyz"]
    return {"cp": Pose(Point(*r["position"]), Quaternion(x, y, z, w)), "result": r["result"], "message": r["message"]}


SERVICES = {"forward_kinematics": (lambda req: {"jp": list(req.jp)}, _fk_response),
            "inverse_kinematics": (lambda req: {"jp": list(req.jp), **_pose_dict(req.cp)},
                                   lambda r: {"jp": list(r["jp"]), "result": r["result"], "message": r["message"]})}
"""Service kind -> (its request read into a dict, the handler's dict made into the response's fields)."""


class Ros1Transport:
    """rospy publishers and subscribers of the bridge's topic kinds: a ``transport.Transport``."""

    name = "ros1"

    def __init__(self, node: str = "vfi_teleop"):
        rospy = self.rospy = import_rospy()
        import geometry_msgs.msg as gm
        import sensor_msgs.msg as sm
        import std_msgs.msg as stdm
        from crtk_msgs.msg import OperatingState, StringStamped
        from crtk_msgs.srv import QueryForwardKinematics, QueryInverseKinematics
        from vfi_teleop_msgs.msg import Constraints, ConstraintState

        self._types = {"joint_state": sm.JointState, "pose": gm.PoseStamped, "wrench": gm.WrenchStamped,
                       "string": stdm.String, "string_stamped": StringStamped, "operating_state": OperatingState,
                       "constraints": Constraints, "joy": sm.Joy, "bool": stdm.Bool, "twist": gm.TwistStamped,
                       "float64": stdm.Float64, "float64_array": stdm.Float64MultiArray, "empty": stdm.Empty,
                       "quaternion": gm.QuaternionStamped, "forward_kinematics": QueryForwardKinematics,
                       "inverse_kinematics": QueryInverseKinematics,
                       "compressed_image": sm.CompressedImage, "camera_info": sm.CameraInfo}
        self._m = (gm, sm, stdm, OperatingState, Constraints, ConstraintState)
        self._pubs: list = []
        self._subs: list = []
        self._srvs: list = []
        self._events: queue.SimpleQueue[str] = queue.SimpleQueue()
        rospy.init_node(node, anonymous=False, disable_signals=True, disable_rosout=True)
        self.master_uri = os.environ.get("ROS_MASTER_URI", "http://localhost:11311")
        self._stop = threading.Event()
        self._pid = self._master_pid()
        self._watch = threading.Thread(target=self._watchdog, name="ros1-master-watch", daemon=True)
        self._watch.start()

    # ------------------------------------------------------------------ the bridge's side
    def now_ns(self) -> int:
        return self.rospy.Time.now().to_nsec()

    def events(self) -> list[str]:
        return drain(self._events)

    def publisher(self, topic: str, kind: str, latch: bool = False):
        pub = self.rospy.Publisher(topic, self._types[kind], queue_size=QUEUE, latch=latch)
        self._pubs.append(pub)
        make = self.MAKE[kind]

        def heard() -> bool:
            return latch or pub.get_num_connections() > 0

        def send(*values) -> None:
            if heard():  # nobody listening: no message made (a latched one is kept)
                pub.publish(make(self, *values))
        send.heard = heard
        return send

    def subscribe(self, topic: str, kind: str, callback, depth: int = QUEUE) -> None:
        read = READ[kind]
        self._subs.append(self.rospy.Subscriber(topic, self._types[kind], lambda msg: callback(read(msg)),
                                                queue_size=depth, tcp_nodelay=True))

    def service(self, name: str, kind: str, handler) -> None:
        """Serve ``name``: ``handler`` gets the request as a dict, returns the response's (``SERVICES``)."""
        srv = self._types[kind]
        read, make = SERVICES[kind]
        self._srvs.append(self.rospy.Service(name, srv, lambda req: srv._response_class(**make(handler(read(req))))))

    def reset(self) -> None:
        for x in self._pubs + self._subs:
            x.unregister()
        for x in self._srvs:
            x.shutdown("the bridge re-attaches")
        self._pubs, self._subs, self._srvs = [], [], []

    def close(self) -> None:
        self._stop.set()
        self.reset()
        self.rospy.signal_shutdown("vfi-teleop crtk: the bridge stopped")
        self._watch.join(2.0)

    # ------------------------------------------------------------------ messages out
    def _stamped(self, msg, stamp: int, frame: str = ""):
        msg.header.stamp = self.rospy.Time(stamp // 1_000_000_000, stamp % 1_000_000_000)
        msg.header.frame_id = frame
        return msg

    def _joint_state(self, stamp, names, position, velocity):
        m = self._m[1].JointState(name=list(names), position=position, velocity=velocity)
        return self._stamped(m, stamp)

    def _pose(self, stamp, frame, p, wxyz):
        gm = self._m[0]
        m = gm.PoseStamped(pose=gm.Pose(gm.Point(*p), gm.Quaternion(wxyz[1], wxyz[2], wxyz[3], wxyz[0])))
        return self._stamped(m, stamp, frame)

    def _wrench(self, stamp, frame, force):
        gm = self._m[0]
        return self._stamped(gm.WrenchStamped(wrench=gm.Wrench(gm.Vector3(*force), gm.Vector3())), stamp, frame)

    def _string(self, text):
        return self._m[2].String(data=text)

    def _operating_state(self, stamp, state, homed, busy):
        return self._stamped(self._m[3](state=state, is_homed=homed, is_busy=busy), stamp)

    def _constraints(self, stamp, entries):
        cs = self._m[5]
        m = self._m[4](constraints=[cs(id=i, kind=k, enabled=e, distance=d, safe_distance=s, violation=v)
                                    for i, k, e, d, s, v in entries])
        return self._stamped(m, stamp)

    def _twist(self, stamp, frame, v, w):
        gm = self._m[0]
        return self._stamped(gm.TwistStamped(twist=gm.Twist(gm.Vector3(*v), gm.Vector3(*w))), stamp, frame)

    def _float64(self, value):
        return self._m[2].Float64(data=value)

    def _bool(self, value):
        return self._m[2].Bool(data=value)

    def _joy(self, stamp, buttons):
        return self._stamped(self._m[1].Joy(buttons=list(buttons)), stamp)

    def _quaternion(self, stamp, frame, wxyz):
        gm = self._m[0]
        return self._stamped(gm.QuaternionStamped(quaternion=gm.Quaternion(wxyz[1], wxyz[2], wxyz[3], wxyz[0])),
                             stamp, frame)

    def _float64_array(self, rows, cols, values):
        stdm = self._m[2]
        dims = [stdm.MultiArrayDimension(label="rows", size=rows, stride=rows * cols),
                stdm.MultiArrayDimension(label="columns", size=cols, stride=cols)]
        return stdm.Float64MultiArray(layout=stdm.MultiArrayLayout(dim=dims, data_offset=0), data=list(values))

    def _compressed_image(self, stamp, frame, fmt, data):
        return self._stamped(self._m[1].CompressedImage(format=fmt, data=bytes(data)), stamp, frame)

    def _camera_info(self, stamp, frame, info):
        m = self._m[1].CameraInfo(height=info.height, width=info.width, distortion_model=info.distortion_model,
                                  D=list(info.D), K=list(info.K), R=list(info.R), P=list(info.P))
        return self._stamped(m, stamp, frame)

    MAKE = {"joint_state": _joint_state, "pose": _pose, "wrench": _wrench, "string": _string,
            "operating_state": _operating_state, "constraints": _constraints, "joy": _joy, "bool": _bool,
            "twist": _twist, "float64": _float64, "float64_array": _float64_array, "quaternion": _quaternion,
            "compressed_image": _compressed_image, "camera_info": _camera_info}
    """Kind -> the function (of the transport and the kind's values) that makes its message."""

    # ------------------------------------------------------------------ the master
    def _master_pid(self) -> int | None:
        from rosgraph.masterapi import Master

        try:
            return Master("/vfi_teleop_watch", master_uri=self.master_uri).getPid()
        except Exception:  # noqa: BLE001 - no master (refused, timed out, ...)
            return None

    def _watchdog(self) -> None:
        lost = self._pid is None
        if lost:
            self._events.put(f"no ROS master at {self.master_uri} yet; waiting for one")
        while not self._stop.wait(WATCH):
            pid = self._master_pid()
            if pid is None and not lost:
                lost = True
                self._events.put(f"the ROS master at {self.master_uri} went away; waiting for it")
            elif pid is not None and (lost or pid != self._pid):
                lost, self._pid = False, pid
                self._register_again()
                self._events.put(f"registered with the ROS master at {self.master_uri} (pid {pid})")

    def _register_again(self) -> None:
        """Every topic of this node registered with the master now answering."""
        from rospy.impl.registration import Registration, RegManager, get_registration_listeners, get_topic_manager

        managers = [x for x in get_registration_listeners().listeners if isinstance(x, RegManager)]
        tm = get_topic_manager()
        for reg in managers:
            for name, impl in list(tm.pubs.items()):
                reg.reg_added(name, impl.type, Registration.PUB)
            for name, impl in list(tm.subs.items()):
                reg.reg_added(name, impl.type, Registration.SUB)
        time.sleep(0)  # let the connection threads the subscriber updates started run
