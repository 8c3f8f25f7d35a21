"""The ROS 2 transport of the bridge over DDS: a ROS 2 node as rmw_cyclonedds_cpp maps one, with Cyclone DDS.

ROS 2's default middleware is DDS; this transport is what a lab's ROS 2 nodes see with no change of
middleware (``crtk ros2 --rmw dds``). What ROS 2's mapping onto DDS fixes, done here:

- a domain participant on ``ROS_DOMAIN_ID`` (``--domain``), its USER_DATA ``enclave=/;``;
- a topic ``/PSM1/measured_cp`` as the DDS topic ``rt/PSM1/measured_cp``, of the DDS type
  ``geometry_msgs::msg::dds_::PoseStamped_``, with the endpoint's USER_DATA ``typehash=RIHS01_...;``
  (REP 2011, the hash of the ``.msg`` definitions: ``recording.msgdef``);
- ROS 2's default QoS as DDS QoS: reliable, volatile, keep last 10; a latched publisher
  (``latch=True``) is transient-local, keep last 1, so a late subscriber gets its last message, as a
  ROS 2 ``transient_local`` subscription does;
- XCDR1 (CDR) payloads, the data representation rmw_cyclonedds uses: the bytes are the bridge's own
  CDR (``ros2_msgs``), handed to Cyclone's C layer as they are (``ddspy_write``, ``ddspy_take``: the
  binding's Python (de)serialisation of a 6-joint JointState costs 90-110 us a message, the bridge's
  template 10 us; the binding is pinned, 11.0.1, as these two calls are not its documented API).

The DDS types are made from the ``.msg`` files (``idl_type``), so a message kind has one definition.
Cyclone's discovery stays on this machine unless told otherwise: the default configuration binds to
127.0.0.1 with unicast discovery of local participants; ``CYCLONEDDS_URI`` (Cyclone's own variable),
when set, replaces it, to reach other machines or ROS 2 nodes with another configuration.
Received samples are handed to one thread that runs the bridge's callbacks (Cyclone's threads never
wait for the bridge).
"""

from __future__ import annotations

import dataclasses
import os
import queue
import threading
import time
import types as pytypes
from functools import cache

from ..recording import msgdef
from . import ros2_msgs
from .ros2 import carries, dispatch, receiver
from .transport import drain

INSTALL = "pip install 'cyclonedds==11.0.1' (or the project's ros2 extra)"
LOCAL_CONFIG = """<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface address="127.0.0.1"/>
</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>
<MaxAutoParticipantIndex>60</MaxAutoParticipantIndex><Peers><Peer address="127.0.0.1"/></Peers></Discovery>
</Domain></CycloneDDS>"""
"""Cyclone's configuration when ``CYCLONEDDS_URI`` is unset: this machine only (the loopback interface,
unicast discovery of up to 60 local participants: a ROS 2 node there needs the same)."""
HISTORY = 10  # ROS 2's default depth
_PRIMITIVES = {"bool": bool, "byte": "uint8", "char": "uint8", "int8": "int8", "uint8": "uint8", "int16": "int16",
               "uint16": "uint16", "int32": "int32", "uint32": "uint32", "int64": "int64", "uint64": "uint64",
               "float32": "float32", "float64": "float64", "string": str}


class DdsUnavailable(RuntimeError):
    """The cyclonedds binding is missing or cannot start a participant (the message says which)."""


def import_cyclonedds():
    try:
        import cyclonedds.domain  # noqa: F401
    except ImportError:
        raise DdsUnavailable(f"the DDS transport needs the cyclonedds binding: {INSTALL}") from None
    import cyclonedds

    return cyclonedds


def topic_name(topic: str) -> str:
    """ROS 2's topic ``/PSM1/measured_cp`` as its DDS topic: ``rt/PSM1/measured_cp``."""
    return "rt/" + topic.strip("/")


@cache
def idl_type(type_name: str) -> type:
    """The Cyclone type of ``pkg/msg/Type``, its fields from the ``.msg`` file, named as ROS 2 names it in DDS."""
    import cyclonedds.idl.types as t
    from cyclonedds.idl import IdlStruct

    def field_type(f: msgdef.Field):
        base = _PRIMITIVES.get(f.type) or idl_type(f.type)
        base = getattr(t, base) if isinstance(base, str) else base
        if f.array is None:
            return base
        if f.fixed:
            return t.array[base, f.size]
        return t.sequence[base, f.size] if f.size else t.sequence[base]

    m = msgdef.message(type_name)
    annotations = {f.name: field_type(f) for f in m.fields}
    short = ros2_msgs.dds_name(type_name).rsplit("::", 1)[1]
    cls = pytypes.new_class(short, (IdlStruct,), {"typename": ros2_msgs.dds_name(type_name)},
                            lambda ns: ns.update(__annotations__=annotations))
    return dataclasses.dataclass(cls)


class DdsTransport:
    """Cyclone DDS writers and readers of the bridge's topic kinds: a ``transport.Transport``."""

    name = "ros2"

    def __init__(self, node: str = "vfi_teleop", domain: int = 0):
        import_cyclonedds()
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import Domain, DomainParticipant

        if not (isinstance(domain, int) and 0 <= domain <= 232):
            raise ValueError(f"--domain {domain!r}: not a ROS_DOMAIN_ID; allowed: an integer 0..232")
        self.node, self.domain, self._policy, self._qos = node, domain, Policy, Qos
        try:
            if not os.environ.get("CYCLONEDDS_URI"):
                _local_domain(Domain, domain)
            self.participant = DomainParticipant(domain, qos=Qos(Policy.Userdata(b"enclave=/;")))
        except Exception as exc:  # noqa: BLE001 - Cyclone's DDSException (a configuration it cannot use)
            raise DdsUnavailable(f"DDS domain {domain}: Cyclone cannot start a participant: {exc}") from None
        self._topics: dict[str, object] = {}
        self._declared: list = []
        self._events: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._dispatch, name="dds-callbacks", daemon=True)
        self._thread.start()

    def _endpoint_qos(self, type_name: str, latch: bool):
        p = self._policy
        durability = p.Durability.TransientLocal if latch else p.Durability.Volatile
        return self._qos(p.Reliability.Reliable(max_blocking_time=100_000_000), durability,
                         p.History.KeepLast(1 if latch else HISTORY),
                         p.DataRepresentation(use_cdrv0_representation=True),
                         p.Userdata(f"typehash={msgdef.type_hash(type_name)};".encode()))

    def _topic(self, topic: str, type_name: str):
        from cyclonedds.topic import Topic

        name = topic_name(topic)
        if name not in self._topics:
            self._topics[name] = Topic(self.participant, name, idl_type(type_name))
        return self._topics[name]

    # ------------------------------------------------------------------ the bridge's side
    def now_ns(self) -> int:
        return time.time_ns()

    def events(self) -> list[str]:
        return drain(self._events)

    def publisher(self, topic: str, kind: str, latch: bool = False):
        """``latch``: transient-local, keep last 1 (a late transient-local subscriber gets the last message)."""
        from cyclonedds._clayer import ddspy_write
        from cyclonedds.pub import DataWriter

        type_name = ros2_msgs.KINDS[kind]
        writer = DataWriter(self.participant, self._topic(topic, type_name), qos=self._endpoint_qos(type_name, latch))
        self._declared.append(writer)
        encode, ref = ros2_msgs.ENCODE[kind], writer._ref

        def publish(*values):
            data = encode(*values)
            ddspy_write(ref, data + b"\0" * (-len(data) % 4))  # Cyclone wants whole 4-byte words
        return publish

    carries = staticmethod(carries)

    def service(self, name: str, kind: str, handler) -> None:
        """No service on ROS 2 yet (``carries`` says so: the bridge does not call this)."""
        raise ValueError(f"{name}: the DDS transport serves no {kind} yet; allowed: topics")

    def subscribe(self, topic: str, kind: str, callback, depth: int = HISTORY) -> None:
        """``depth`` 1: the newest message replaces one still waiting (a servo command's depth one)."""
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, Listener, SampleState, ViewState
        from cyclonedds.sub import DataReader

        ANY = SampleState.Any | ViewState.Any | InstanceState.Any
        type_name = ros2_msgs.KINDS[kind]
        hand = receiver(self._inbox, ros2_msgs.READ[kind], callback, depth)

        def available(reader) -> None:
            for data, info in ddspy_take(reader._ref, ANY, HISTORY):
                if info.valid_data:  # not a disposed instance's notice
                    hand(data)
        reader = DataReader(self.participant, self._topic(topic, type_name),
                            qos=self._endpoint_qos(type_name, False), listener=Listener(on_data_available=available))
        self._declared.append(reader)

    def _dispatch(self) -> None:
        dispatch(self._inbox)

    def reset(self) -> None:
        for entity in reversed(self._declared + list(self._topics.values())):
            _delete(entity)
        self._declared, self._topics = [], {}

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._inbox.put(None)
        self.reset()
        self._thread.join(2.0)
        _delete(self.participant)


@cache
def _local_domain(domain_class, domain: int):
    """The domain ``domain`` with ``LOCAL_CONFIG``, made once a process (Cyclone refuses a second), kept."""
    return domain_class(domain, LOCAL_CONFIG)


def _delete(entity) -> None:
    """Delete a Cyclone entity now (the binding keeps every entity in a table of its own, so dropping the
    last reference does not; its ``__del__`` is the binding's delete)."""
    entity.__del__()
