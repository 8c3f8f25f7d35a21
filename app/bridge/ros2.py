"""The ROS 2 transport of the bridge: a ROS 2 node in rmw_zenoh's wire format, with eclipse-zenoh.

What rmw_zenoh_cpp's design document (docs/design.md of ros2/rmw_zenoh) fixes, done here:

- one zenoh session (peer mode, connecting to the router ``--zenoh``, default rmw_zenohd's
  tcp/127.0.0.1:7447, listening on 127.0.0.1 for direct peer links, no multicast scouting);
- a topic's data under ``<domain>/<topic without its leading />/<DDS type name>/<RIHS01 hash>``
  (``recording.msgdef``), CDR payloads (``ros2_msgs``);
- the graph as liveliness tokens: the node's
  ``@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<node>`` and one per
  publisher (MP) or subscription (MS): ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<MP|MS>/
  <enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<QoS>``, a ``/`` inside a part written ``%``
  (an empty enclave or the root namespace: ``%``); QoS reliable, volatile, keep last 10
  (``::,10:,:,:,,``);
- every sample's attachment: the publisher's sequence number (int64, from 1), its source
  timestamp (int64 ns) and GID (16 bytes, after its length 16), little endian.

A subscription takes every type hash of its type name (``.../<type>/*``), so a peer of a ROS 2
release before type hashes (which writes ``TypeHashNotSupported``) reaches the bridge too.
Received samples are handed to one thread that runs the bridge's callbacks (a move_cp waits
until the control loop applied it; zenoh's own threads never wait for the bridge).

The router going away and coming back: zenoh reconnects the session by itself and declares
its tokens, publishers and subscribers again; a watchdog says both on status.
"""

from __future__ import annotations

import json
import os
import queue
import re
import struct
import threading
import time

from ..recording.msgdef import type_hash
from . import ros2_msgs
from .transport import drain

ADMIN = "@ros2_lv"
QOS = "::,10:,:,:,,"  # rmw_zenoh's QoS part: reliable, volatile, keep last 10, the rest default
QOS_LATCHED = ":1:,1:,:,:,,"  # transient local (RMW_QOS_POLICY_DURABILITY_TRANSIENT_LOCAL = 1), keep last 1
WATCH = 0.5  # s between looks at the router
LISTEN = "tcp/127.0.0.1:0"
INSTALL = "pip install 'eclipse-zenoh>=1.10,<1.11' (or the project's test extra)"


class ZenohUnavailable(RuntimeError):
    """eclipse-zenoh is missing or the zenoh options are wrong (the message says which)."""


def import_zenoh():
    try:
        import zenoh
    except ImportError:
        raise ZenohUnavailable(f"the ROS 2 transport needs eclipse-zenoh: {INSTALL}") from None
    return zenoh


def import_zenoh_ext():
    import zenoh.ext

    return zenoh.ext


def mangle(name: str) -> str:
    """A name as one part of a key expression: ``/`` written ``%`` (empty: ``%``)."""
    return name.replace("/", "%") or "%"


def data_key(domain: int, topic: str, type_name: str, rihs01: str) -> str:
    return f"{domain}/{topic.strip('/')}/{ros2_msgs.dds_name(type_name)}/{rihs01}"


def attachment(sequence: int, stamp_ns: int, gid: bytes) -> bytes:
    return struct.pack("<qqB", sequence, stamp_ns, len(gid)) + gid


ENDPOINT = re.compile(r"^[a-z0-9]+/\S+$")


def session_config(zenoh, endpoint: str, listen: str = LISTEN):
    if not ENDPOINT.match(endpoint):
        raise ZenohUnavailable(f"--zenoh {endpoint!r} is not a zenoh endpoint; allowed: <protocol>/<address>, "
                               "e.g. tcp/127.0.0.1:7447")
    conf = zenoh.Config()
    try:
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("timestamping/enabled", "true")  # an advanced publisher's cache needs it (rmw_zenoh's too)
    except Exception:  # noqa: BLE001 - zenoh's ZError (its text names its own source files)
        raise ZenohUnavailable(f"--zenoh {endpoint!r}: zenoh cannot read it; allowed: <protocol>/<address>, "
                               "e.g. tcp/127.0.0.1:7447") from None
    return conf


def receiver(inbox: queue.SimpleQueue, read, callback, depth: int = 10):
    """What a subscription hands each received CDR message to: ``inbox``, for ``dispatch``'s thread;
    ``depth`` 1: a slot the newest message replaces while one waits (a servo command's depth one)."""
    if depth != 1:
        return lambda data: inbox.put((read, callback, data))
    slot: dict = {}

    def hand(data: bytes) -> None:
        fresh = "data" not in slot
        slot["data"] = data
        if fresh:
            inbox.put((read, callback, slot))
    return hand


def dispatch(inbox: queue.SimpleQueue) -> None:
    """Run the callbacks of ``inbox``'s messages, one at a time, until a None; a message its reader
    cannot read is dropped."""
    while True:
        item = inbox.get()
        if item is None:
            return
        read, callback, data = item
        if isinstance(data, dict):  # a depth-one slot: its newest sample
            data = data.pop("data", None)
            if data is None:
                continue
        try:
            message = read(data)
        except ValueError:  # not this type's CDR (UnicodeDecodeError is one too)
            continue
        callback(message)


def carries(way: str, kind: str) -> bool:
    """Whether ROS 2 has ``kind`` for ``way``: every topic kind, no service yet."""
    return kind in {"out": ros2_msgs.ENCODE, "in": ros2_msgs.READ}.get(way, ())


class Ros2Transport:
    """Zenoh publishers and subscribers of the bridge's topic kinds: a ``transport.Transport``."""

    name = "ros2"

    carries = staticmethod(carries)

    def service(self, name: str, kind: str, handler) -> None:
        """No service on ROS 2 yet (``carries`` says so: the bridge does not call this)."""
        raise ValueError(f"{name}: the ROS 2 transport serves no {kind} yet; allowed: topics")

    def __init__(self, node: str = "vfi_teleop", endpoint: str = "tcp/127.0.0.1:7447", domain: int = 0):
        zenoh = import_zenoh()
        if not (isinstance(domain, int) and 0 <= domain <= 232):
            raise ValueError(f"--domain {domain!r}: not a ROS_DOMAIN_ID; allowed: an integer 0..232")
        self.node, self.endpoint, self.domain = node, endpoint, domain
        conf = session_config(zenoh, endpoint)
        try:
            self.session = zenoh.open(conf)
        except Exception as exc:  # noqa: BLE001 - a locator zenoh cannot use (bad scheme, port, ...)
            why = str(exc).split(" at /", 1)[0]  # without the path of zenoh's own source file
            raise ZenohUnavailable(f"--zenoh {endpoint!r}: {why}") from None
        self.zid = str(self.session.zid())
        self._entity = 0  # the node is entity 0 of the session; its topics 1, 2, ...
        self._node_token = self.session.liveliness().declare_token(self._prefix(0, "NN"))
        self._declared: list = []  # publishers, subscribers and their tokens
        self._events: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._dispatch, name="ros2-callbacks", daemon=True),
                         threading.Thread(target=self._watchdog, name="ros2-router-watch", daemon=True)]
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------ names
    def _prefix(self, entity: int, kind: str) -> str:
        return f"{ADMIN}/{self.domain}/{self.zid}/0/{entity}/{kind}/%/%/{mangle(self.node)}"

    def _token(self, kind: str, topic: str, type_name: str, qos: str = QOS) -> str:
        self._entity += 1
        return (f"{self._prefix(self._entity, kind)}/{mangle(topic)}/{ros2_msgs.dds_name(type_name)}/"
                f"{type_hash(type_name)}/{qos}")

    # ------------------------------------------------------------------ the bridge's side
    def now_ns(self) -> int:
        return time.time_ns()

    def events(self) -> list[str]:
        return drain(self._events)

    def publisher(self, topic: str, kind: str, latch: bool = False):
        """``latch``: transient local as rmw_zenoh makes it: an advanced publisher whose cache keeps the
        last sample for a subscriber that joins late (an advanced subscriber detecting late publishers
        queries it), its token's QoS transient local, keep last 1."""
        type_name = ros2_msgs.KINDS[kind]
        key = data_key(self.domain, topic, type_name, type_hash(type_name))
        if latch:
            ext = import_zenoh_ext()
            pub = ext.declare_advanced_publisher(self.session, key, cache=ext.CacheConfig(max_samples=1),
                                                 publisher_detection=True)
        else:
            pub = self.session.declare_publisher(key)
        token = self.session.liveliness().declare_token(self._token("MP", topic, type_name,
                                                                    QOS_LATCHED if latch else QOS))
        self._declared += [pub, token]
        encode, gid, sequence = ros2_msgs.ENCODE[kind], os.urandom(16), [0]

        def publish(*values):
            sequence[0] += 1
            pub.put(encode(*values), attachment=attachment(sequence[0], time.time_ns(), gid))
        return publish

    def subscribe(self, topic: str, kind: str, callback, depth: int = 10) -> None:
        """``depth`` 1: a slot the newest sample replaces while one waits (the dispatcher takes it)."""
        type_name = ros2_msgs.KINDS[kind]
        read = ros2_msgs.READ[kind]
        key = f"{self.domain}/{topic.strip('/')}/{ros2_msgs.dds_name(type_name)}/*"
        hand = receiver(self._inbox, read, callback, depth)
        sub = self.session.declare_subscriber(key, lambda sample: hand(sample.payload.to_bytes()))
        token = self.session.liveliness().declare_token(self._token("MS", topic, type_name))
        self._declared += [sub, token]

    def _dispatch(self) -> None:
        dispatch(self._inbox)

    def reset(self) -> None:
        for x in reversed(self._declared):
            try:
                x.undeclare()
            except Exception:  # noqa: BLE001 - already undeclared with a closed session
                pass
        self._declared = []

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._inbox.put(None)
        self.reset()
        for t in self._threads:
            t.join(2.0)
        try:
            self.session.close()
        except Exception:  # noqa: BLE001 - closing a session twice
            pass

    # ------------------------------------------------------------------ the router
    def _routers(self) -> int:
        try:
            return len(list(self.session.info.routers_zid()))
        except Exception:  # noqa: BLE001 - the session closed under us
            return 0

    def _watchdog(self) -> None:
        up = self._routers() > 0
        if not up:
            self._events.put(f"no zenoh router at {self.endpoint} yet; waiting for one (zenoh retries)")
        while not self._stop.wait(WATCH):
            now = self._routers() > 0
            if now != up:
                up = now
                self._events.put(f"connected to the zenoh router at {self.endpoint}" if up else
                                 f"the zenoh router at {self.endpoint} went away; waiting for it (zenoh retries)")
