"""The CRTK link to a real arm and a real master on ROS 2, in rmw_zenoh's wire format (eclipse-zenoh).

The same topics, checks and public interface as ``ros1`` (``arm.ArmLink``, ``arm.MasterLink``): the
arm's ``measured_js``, ``operating_state`` and ``jaw/measured_js`` in, ``servo_jp``,
``jaw/servo_jp`` and ``state_command`` out; a master's ``measured_cp``, ``gripper/measured_js``,
the pedals and ``console/operator_present`` in, ``body/servo_cf`` out after
``body/set_cf_orientation_absolute`` true. The node is the bridge's (``bridge.ros2.Ros2Transport``:
one peer session on the router, the node's liveliness token, the router watch, one receive thread),
with ``Node``'s topics of any type as CDR bytes (key expressions, tokens and attachments as
``bridge.ros2``'s).

rmw_zenoh's volatile QoS keeps no latched message: the master says
``set_cf_orientation_absolute`` again every ``ABSOLUTE_EVERY`` s. The router going away: the arm
holds at once with the reason ("the zenoh router ... went away"), though zenoh's direct peer links
may still carry samples, since nothing new can join the graph and the link cannot tell a lost
arm from a quiet one; the router back, nothing resumes until the operator clutches in.
"""

from __future__ import annotations

import os
import re
import threading
import time
from collections.abc import Callable
from functools import lru_cache

from ...recording.msgdef import type_hash
from ...recording.ros2 import CdrTemplate
from ..ros2 import ADMIN, Ros2Transport, attachment, data_key
from ..ros2_msgs import _Reader, dds_name, joint_state, read_joy, read_pose, wrench
from .arm import CLUTCH, COAG, OPERATOR, ArmLink, MasterLink

ENDPOINT = "tcp/127.0.0.1:7447"  # rmw_zenohd's
JS, STATE, STRING = "sensor_msgs/msg/JointState", "crtk_msgs/msg/OperatingState", "crtk_msgs/msg/StringStamped"
POSE, JOY, WRENCH, BOOL = ("geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/Joy", "geometry_msgs/msg/WrenchStamped",
                           "std_msgs/msg/Bool")
ROS2_TYPES = {"measured_js": JS, "jaw/measured_js": JS, "measured_cp": POSE, "operating_state": STATE,
              "servo_jp": JS, "jaw/servo_jp": JS, "state_command": STRING}
"""An arm's CRTK topics (under its namespace) -> their ROS 2 types."""
ABSOLUTE_EVERY = 1.0  # s between two set_cf_orientation_absolute
ROUTER_WATCH = 0.05  # s between two looks at the router by an arm's link


# ---------------------------------------------------------------------------------------- CDR
def read_joint_state(data: bytes) -> tuple[float, tuple[str, ...], tuple[float, ...]]:
    """(header stamp s, names, positions) of a sensor_msgs/JointState."""
    r = _Reader(data)
    stamp, _ = r.header()
    names = tuple(r.string() for _ in range(r.count()))
    return stamp, names, tuple(r.array("d", 8))


def read_operating_state(data: bytes) -> tuple[str, bool]:
    """(state, is_homed) of a crtk_msgs/OperatingState."""
    r = _Reader(data)
    r.header()
    state = r.string()
    return state, bool(r.take("<?", 1, 1)[0])


@lru_cache(16)
def _string_stamped(text: str) -> CdrTemplate:
    return CdrTemplate(STRING, {"string": text})


def string_stamped(stamp_ns: int, text: str) -> bytes:
    return _string_stamped(text).message({"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000})


def bool_message(value: bool) -> bytes:
    return CdrTemplate(BOOL, {}, {"data": "data"}).message({"data": value})


# ---------------------------------------------------------------------------------------- the node
class Publisher:
    """A zenoh publisher of one topic's CDR bytes, with rmw_zenoh's attachment."""

    def __init__(self, pub, topic: str):
        self.pub, self.name = pub, topic
        self._gid, self._sequence = os.urandom(16), 0

    def put(self, data: bytes) -> None:
        self._sequence += 1
        self.pub.put(data, attachment=attachment(self._sequence, time.time_ns(), self._gid))

    def matching(self) -> bool:
        """Whether a subscriber of the topic is reached (zenoh's matching status)."""
        try:
            return bool(self.pub.matching_status.matching)
        except Exception:  # noqa: BLE001 - the session closed under us
            return False


class Node(Ros2Transport):
    """A ROS 2 node (``bridge.ros2.Ros2Transport``) whose topics are of any type, as CDR bytes."""

    def publisher_of(self, topic: str, type_name: str) -> Publisher:
        pub = self.session.declare_publisher(data_key(self.domain, topic, type_name, type_hash(type_name)))
        token = self.session.liveliness().declare_token(self._token("MP", topic, type_name))
        self._declared += [pub, token]
        return Publisher(pub, topic)

    def subscribe_to(self, topic: str, type_name: str, read, callback) -> None:
        """``callback(read(bytes))`` for each sample, on the node's receive thread (ValueError: dropped)."""
        key = f"{self.domain}/{topic.strip('/')}/{dds_name(type_name)}/*"
        sub = self.session.declare_subscriber(key, lambda s: self._inbox.put((read, self._guarded(callback),
                                                                              s.payload.to_bytes())))
        token = self.session.liveliness().declare_token(self._token("MS", topic, type_name))
        self._declared += [sub, token]

    def _guarded(self, callback):
        """The callback, its exception said on ``events`` rather than ending the receive thread."""
        def run(message):
            try:
                callback(message)
            except Exception as exc:  # noqa: BLE001 - a callback's bug must not stop every topic's samples
                self._events.put(f"a receive callback failed: {type(exc).__name__}: {exc}")
        return run

    def router_up(self) -> bool:
        return self._routers() > 0

    def tokens(self, timeout: float = 2.0) -> list[str]:
        """The liveliness tokens of the domain (what ``ros2 node list``/``topic list`` read)."""
        try:
            return [str(r.ok.key_expr) for r in self.session.liveliness().get(f"{ADMIN}/{self.domain}/**",
                                                                              timeout=timeout) if r.ok]
        except Exception:  # noqa: BLE001 - the router is away
            return []


def node_name(prefix: str, ns: str) -> str:
    """A ROS 2 node name of one link: ``vfi_teleop_arm_PSM1`` (a node name is letters, digits and _)."""
    return prefix + "_" + re.sub(r"[^A-Za-z0-9_]", "_", ns.strip("/"))


# ---------------------------------------------------------------------------------------- the arm
class RemoteArm(ArmLink):
    """One CRTK arm on ROS 2 (``arm.ArmLink``); ``endpoint``, ``domain``: the zenoh router and ROS_DOMAIN_ID."""

    transport = "ros2"

    @property
    def graph(self) -> str:
        return f"the zenoh router at {self.endpoint}, ROS_DOMAIN_ID {self.domain}"

    def __init__(self, *args, endpoint: str = ENDPOINT, domain: int = 0, node: str | None = None, **kw):
        super().__init__(*args, **kw)
        self.endpoint, self.domain, self.node_name = endpoint, domain, node or node_name("vfi_teleop_arm", self.ns)
        self.node: Node | None = None
        self._router: threading.Thread | None = None

    def _start(self) -> None:
        self.node = Node(self.node_name, self.endpoint, self.domain)

    def _subscribe(self) -> None:
        sub = self.node.subscribe_to
        sub(self.ns + "/measured_js", JS, read_joint_state, lambda m: self._measured(m[2], m[1], m[0]))
        sub(self.ns + "/operating_state", STATE, read_operating_state, lambda m: self._state(*m))
        if self.jaw_range is not None:
            sub(self.ns + "/jaw/measured_js", JS, read_joint_state, lambda m: self._jaw_measured(m[2], m[1], m[0]))

    def _open_publishers(self) -> None:
        topics = ("servo_jp", "state_command") + (("jaw/servo_jp",) if self.jaw_range is not None else ())
        self.pub = {k: self.node.publisher_of(f"{self.ns}/{k}", ROS2_TYPES[k]) for k in topics}
        self._router = threading.Thread(target=self._watch_router, name=f"remote-arm-router{self.ns}", daemon=True)
        self._router.start()

    def _deaf(self) -> list[str]:
        return [p.name for p in self.pub.values() if not p.matching()]

    def _send(self, which: str, values) -> None:
        now = time.time_ns()
        if which == "state_command":
            data = string_stamped(now, values)
        else:
            data = joint_state(now, self.names if which == "servo_jp" else (), values, ())
        self.pub[which].put(data)

    def _unsubscribe(self) -> None:
        node, self.node = self.node, None
        if node is not None:
            node.close()
        if self._router is not None:
            self._router.join(1.0)

    def _watch_router(self) -> None:
        """Hold the arm, with the reason, as soon as the router is seen away; say when it is back."""
        up = True
        while not self._stop:
            node = self.node
            if node is None:
                return  # closed
            now_up = node.router_up()
            if now_up != up:
                up = now_up
                why = (f"the zenoh router at {self.endpoint} is back" if up else
                       f"the zenoh router at {self.endpoint} went away (no new peer can join the graph)")
                if not up:
                    self.gate.hold(why, time.monotonic())
                with self._wake:
                    self._events.append((time.monotonic(), why))
            time.sleep(ROUTER_WATCH)

    def reengage(self) -> str | None:
        if self.node is not None and not self.node.router_up():
            return f"the zenoh router at {self.endpoint} is away"
        return super().reengage()


# ---------------------------------------------------------------------------------------- the master
class RemoteMaster(MasterLink):
    """One CRTK master on ROS 2 (``arm.MasterLink``)."""

    def __init__(self, ns: str, device: str = "mtm", bound: float | None = None, rate: float | None = None,
                 endpoint: str = ENDPOINT, domain: int = 0, node: str | None = None,
                 on_sample: Callable[[tuple], None] | None = None):
        super().__init__(ns, device, bound, rate, on_sample)
        self.endpoint, self.domain, self.node_name = endpoint, domain, node or node_name("vfi_teleop_master", self.ns)
        self.node: Node | None = None
        self._absolute_due = 0.0

    def connect(self) -> None:
        node = self.node = Node(self.node_name, self.endpoint, self.domain)
        node.subscribe_to(self.ns + "/measured_cp", POSE, read_pose,
                          lambda m: self._pose(m["position"], m["wxyz"], m["stamp"]))
        node.subscribe_to(self.ns + "/gripper/measured_js", JS, read_joint_state, lambda m: self._gripper(m[2]))
        node.subscribe_to(CLUTCH, JOY, read_joy, lambda m: self._clutch(m["buttons"]))
        for topic in (COAG, OPERATOR):
            node.subscribe_to(topic, JOY, read_joy, lambda m: self._present(m["buttons"]))
        self.pub = {"servo_cf": node.publisher_of(self.ns + "/body/servo_cf", WRENCH),
                    "absolute": node.publisher_of(self.ns + "/body/set_cf_orientation_absolute", BOOL)}
        self._say_absolute()

    def _say_absolute(self) -> None:
        now = time.monotonic()
        if now >= self._absolute_due:
            self._absolute_due = now + ABSOLUTE_EVERY
            self.pub["absolute"].put(bool_message(True))

    def _send_force(self, force: tuple[float, float, float]) -> None:
        self._say_absolute()
        self.pub["servo_cf"].put(wrench(time.time_ns(), "", force))

    def close(self) -> None:
        node, self.node, self.pub = self.node, None, {}
        if node is not None:
            node.close()
