"""A ROS 2 client of ``vfi-teleop crtk ros2 --rmw dds`` as a ROS 2 node on DDS would be: a Cyclone DDS
participant that reads and writes the topics by their ROS 2 DDS names (``rt/PSM1/measured_cp``) and
types (``geometry_msgs::msg::dds_::PoseStamped_``), declared below by hand from the ROS 2 message
packages' fields (not from the bridge's ``.msg`` files or its code), with ROS 2's default QoS
(reliable, volatile, keep last 10). The same ``Client`` interface as ``crtk_ros2_client`` (zenoh), so
the tests' scenarios (tests/app/bridge/ros2_client.py) run on either.

    CYCLONEDDS_URI=... python crtk_dds_client.py stream DOMAIN NAMESPACE '{"rate": 500, "seconds": 10}'
"""
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cyclonedds.idl.types as t
from cyclonedds.core import Listener, Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run as a script: the project's app
from app.tools.crtk_ros2_client import Client as ZenohClient  # noqa: E402

LOCALHOST = ("<CycloneDDS><Domain id='any'><General><Interfaces><NetworkInterface address='127.0.0.1'/></Interfaces>"
             "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
             "<MaxAutoParticipantIndex>60</MaxAutoParticipantIndex><Peers><Peer address='127.0.0.1'/></Peers>"
             "</Discovery></Domain></CycloneDDS>")
"""The CYCLONEDDS_URI a ROS 2 node on this machine needs to find the bridge's default (loopback) participant."""


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@dataclass
class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header = field(default_factory=Header)
    name: t.sequence[str] = field(default_factory=list)
    position: t.sequence[t.float64] = field(default_factory=list)
    velocity: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


@dataclass
class StringStamped(IdlStruct, typename="crtk_msgs::msg::dds_::StringStamped_"):
    header: Header = field(default_factory=Header)
    string: str = ""


@dataclass
class OperatingState(IdlStruct, typename="crtk_msgs::msg::dds_::OperatingState_"):
    header: Header = field(default_factory=Header)
    state: str = ""
    is_homed: bool = False
    is_busy: bool = False


@dataclass
class ConstraintState(IdlStruct, typename="vfi_teleop_msgs::msg::dds_::ConstraintState_"):
    id: str = ""
    kind: str = ""
    enabled: bool = False
    distance: t.float64 = 0.0
    safe_distance: t.float64 = 0.0
    violation: t.float64 = 0.0


@dataclass
class Constraints(IdlStruct, typename="vfi_teleop_msgs::msg::dds_::Constraints_"):
    header: Header = field(default_factory=Header)
    constraints: t.sequence[ConstraintState] = field(default_factory=list)


TYPES = {"geometry_msgs/msg/PoseStamped": PoseStamped, "geometry_msgs/msg/WrenchStamped": WrenchStamped,
         "sensor_msgs/msg/JointState": JointState, "std_msgs/msg/String": String,
         "crtk_msgs/msg/StringStamped": StringStamped, "crtk_msgs/msg/OperatingState": OperatingState,
         "vfi_teleop_msgs/msg/Constraints": Constraints}


def ros2_qos(transient_local: bool = False) -> Qos:
    """ROS 2's default QoS (reliable, volatile, keep last 10), or a latched topic's (transient local)."""
    durability = Policy.Durability.TransientLocal if transient_local else Policy.Durability.Volatile
    return Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000), durability,
               Policy.History.KeepLast(1 if transient_local else 10),
               Policy.DataRepresentation(use_cdrv0_representation=True))


class _Publisher:
    def __init__(self, writer: DataWriter, kind: type):
        self.writer, self.kind = writer, kind

    def publish(self, **fields) -> None:
        self.writer.write(self.kind(**{k: list(v) if hasattr(v, "tolist") else v for k, v in fields.items()}))


class Client:
    def __init__(self, domain: int, ns: str):
        self.participant = DomainParticipant(domain)
        self.ns, self.topics = ns, {}
        self.latest, self.count, self.errors, self.subs, self.pubs = {}, {}, [], [], {}
        self.event = threading.Event()

    def _topic(self, topic: str, msg_type: str) -> Topic:
        name = "rt" + (topic if topic.startswith("/") else f"/{self.ns}/{topic}")
        if name not in self.topics:
            self.topics[name] = Topic(self.participant, name, TYPES[msg_type])
        return self.topics[name]

    def sub(self, topic: str, msg_type: str, cb=None, transient_local: bool = False):
        def available(reader, topic=topic):
            for msg in reader.take(10):
                self.latest[topic] = msg
                self.count[topic] = self.count.get(topic, 0) + 1
                if cb:
                    cb(msg)
            self.event.set()
        self.subs.append(DataReader(self.participant, self._topic(topic, msg_type), qos=ros2_qos(transient_local),
                                    listener=Listener(on_data_available=available)))

    def pub(self, topic: str, msg_type: str):
        writer = DataWriter(self.participant, self._topic(topic, msg_type), qos=ros2_qos())
        self.pubs[topic] = _Publisher(writer, TYPES[msg_type])
        return self.pubs[topic]

    wait = ZenohClient.wait  # the same polling as the zenoh client's

    def pose(self, p, xyzw, frame="world"):
        now = time.time_ns()
        return {"header": Header(Time(now // 10**9, now % 10**9), frame),
                "pose": Pose(Point(*p), Quaternion(*xyzw))}

    def header(self):
        return Header()


if __name__ == "__main__":
    from app.tools.crtk_ros2_client import main, scenario_stream

    main({"stream": scenario_stream}, Client)
