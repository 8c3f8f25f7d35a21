"""A fault injector between a CRTK arm and the link that drives it, on ROS 1 and ROS 2, and process faults.

``Relay(arm="PSM1_arm", served="PSM1")`` serves ``/PSM1/*`` from ``/PSM1_arm/*``: the arm's state
topics (``STATE``) from the arm to the served namespace, the command topics (``COMMANDS``) back
(``topics``: only some of them).
``fault(topic, ...)`` makes the next ``count`` messages of one topic (every one while ``count`` is
None) late by ``delay`` s, dropped, sent ``1 + duplicate`` times, swapped with the message after
them (``reorder``), or corrupted (``corrupt="nan"``: the first position NaN; ``"names"``: the
joint names wrong). Messages go out in order of their due time from one sending thread, so rospy's
callback threads never wait. ``received[topic]`` and ``forwarded[topic]`` count what came and went.
``Ros2Relay`` is the same on ROS 2 (rmw_zenoh's format, a node of its own on the router): it
forwards the CDR bytes as they came. Both are ``RelayCore`` with their middleware's I/O.

``stop``/``resume``/``kill`` send SIGSTOP/SIGCONT/SIGKILL to a process (the arm's; a process group
with ``group=True``), ``kill_master`` kills the ROS master itself, ``terminate`` ends a process.
"""

from __future__ import annotations

import copy
import heapq
import itertools
import math
import os
import signal
import subprocess
import threading
import time
import xmlrpc.client
from dataclasses import dataclass

from ..ros2_msgs import _Reader, joint_state
from .ros1 import ros1_node
from .ros2 import ROS2_TYPES, Node

STATE = ("measured_js", "jaw/measured_js", "measured_cp", "operating_state")
COMMANDS = ("servo_jp", "jaw/servo_jp", "state_command")
CORRUPTIONS = ("nan", "names")
JOINT_TOPICS = ("measured_js", "jaw/measured_js", "servo_jp", "jaw/servo_jp")  # the ones that can be corrupted


@dataclass
class Fault:
    """What happens to a topic's next ``count`` messages (see the module's docstring)."""

    delay: float = 0.0
    drop: bool = False
    duplicate: int = 0
    reorder: bool = False
    corrupt: str | None = None
    count: int | None = None  # messages still to affect; None: every one


def _types():
    import geometry_msgs.msg as gm
    import sensor_msgs.msg as sm
    from crtk_msgs.msg import OperatingState, StringStamped

    js = sm.JointState
    return {"measured_js": js, "jaw/measured_js": js, "measured_cp": gm.PoseStamped,
            "operating_state": OperatingState, "servo_jp": js, "jaw/servo_jp": js, "state_command": StringStamped}


def corrupted(msg, how: str):
    """A copy of a JointState with its first position NaN (``nan``) or its names wrong (``names``)."""
    out = copy.deepcopy(msg)
    if how == "nan":
        out.position = [math.nan, *list(out.position)[1:]]
    else:
        out.name = [f"not_{n}" for n in out.name] or ["not_a_joint"]
    return out


class RelayCore:
    """The faults, the counts and the sending thread of a relay; its middleware's part is
    ``_open`` (subscribe ``src``'s topics, a publisher each on ``dst``), ``_send``, ``_corrupt``
    and ``_unregister``."""

    def __init__(self, arm: str, served: str, topics: tuple[str, ...] = STATE + COMMANDS):
        self.arm, self.served = "/" + arm.strip("/"), "/" + served.strip("/")
        self.faults: dict[str, Fault] = {}
        unknown = sorted(set(topics) - set(STATE + COMMANDS))
        if unknown:
            raise ValueError(f"topics {unknown}: not relayed; allowed: {', '.join(STATE + COMMANDS)}")
        self.forwarded = dict.fromkeys(topics, 0)
        self.received = dict.fromkeys(topics, 0)
        self._held: dict[str, object] = {}  # topic -> a message kept back to be reordered
        self._queue: list = []
        self._seq = itertools.count()
        self._cv = threading.Condition()
        self._stop = False
        self._pubs: dict = {}
        for topic in topics:
            src, dst = (self.arm, self.served) if topic in STATE else (self.served, self.arm)
            self._open(topic, f"{src}/{topic}", f"{dst}/{topic}")
        self._sender = threading.Thread(target=self._send_loop, name="fault-relay", daemon=True)
        self._sender.start()

    def _open(self, topic: str, src: str, dst: str) -> None:
        raise NotImplementedError

    def _send(self, topic: str, msg) -> None:
        raise NotImplementedError

    def _corrupt(self, msg, how: str):
        raise NotImplementedError

    def _unregister(self) -> None:
        raise NotImplementedError

    def fault(self, topic: str, *, delay: float = 0.0, drop: bool = False, duplicate: int = 0,
              reorder: bool = False, corrupt: str | None = None, count: int | None = None) -> None:
        """Set the fault of ``topic``'s next ``count`` messages (None: every one until ``clear``)."""
        if topic not in self.forwarded:
            raise ValueError(f"topic {topic!r}: not relayed; allowed: {', '.join(self.forwarded)}")
        if corrupt is not None and corrupt not in CORRUPTIONS:
            raise ValueError(f"corrupt {corrupt!r}: unknown; allowed: {', '.join(CORRUPTIONS)}")
        if corrupt is not None and topic not in JOINT_TOPICS:
            raise ValueError(f"corrupt on {topic!r}: allowed only on {', '.join(JOINT_TOPICS)} (JointState)")
        with self._cv:
            self.faults[topic] = Fault(delay, drop, duplicate, reorder, corrupt, count)

    def clear(self, topic: str | None = None) -> None:
        with self._cv:
            if topic is None:
                self.faults.clear()
            else:
                self.faults.pop(topic, None)

    def counts(self, topic: str) -> tuple[int, int, int]:
        """(received, forwarded, waiting to go) of one topic, read together."""
        with self._cv:
            waiting = sum(1 for entry in self._queue if entry[2] == topic) + (topic in self._held)
            return self.received[topic], self.forwarded[topic], waiting

    def _take(self, topic: str) -> Fault | None:
        """The fault for this message (and one message less to affect)."""
        f = self.faults.get(topic)
        if f is None:
            return None
        if f.count is not None:
            f.count -= 1
            if f.count <= 0:
                del self.faults[topic]
        return f

    def _receive(self, msg, topic: str) -> None:
        now = time.monotonic()
        with self._cv:
            self.received[topic] += 1
            f = self._take(topic) or Fault()
            if f.drop:
                return
            if f.corrupt is not None:
                msg = self._corrupt(msg, f.corrupt)
            if f.reorder and topic not in self._held:
                self._held[topic] = msg  # it goes after the next one
                return
            for _ in range(1 + f.duplicate):
                self._put(now + f.delay, topic, msg)
            if topic in self._held:
                self._put(now + f.delay, topic, self._held.pop(topic))

    def _put(self, due: float, topic: str, msg) -> None:
        heapq.heappush(self._queue, (due, next(self._seq), topic, msg))
        self._cv.notify()

    def _send_loop(self) -> None:
        with self._cv:
            while not self._stop:
                if not self._queue:
                    self._cv.wait(0.1)
                    continue
                due, _, topic, msg = self._queue[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self._cv.wait(wait)
                    continue
                heapq.heappop(self._queue)
                self._send(topic, msg)
                self.forwarded[topic] += 1

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._sender.join(1.0)
        self._unregister()


class Relay(RelayCore):
    """Serves ``/<served>/*`` from ``/<arm>/*`` (state topics) and back (commands), with faults, on ROS 1."""

    def __init__(self, arm: str, served: str, topics: tuple[str, ...] = STATE + COMMANDS):
        self.rospy, self._types, self._subs = ros1_node(), _types(), []
        super().__init__(arm, served, topics)

    def _open(self, topic: str, src: str, dst: str) -> None:
        kind, rospy = self._types[topic], self.rospy
        self._pubs[topic] = rospy.Publisher(dst, kind, queue_size=100, latch=topic == "operating_state")
        self._subs.append(rospy.Subscriber(src, kind, self._receive, callback_args=topic, queue_size=100,
                                           tcp_nodelay=True))

    def _send(self, topic: str, msg) -> None:
        self._pubs[topic].publish(msg)

    def _corrupt(self, msg, how: str):
        return corrupted(msg, how)

    def _unregister(self) -> None:
        for x in self._subs + list(self._pubs.values()):
            x.unregister()


class Ros2Relay(RelayCore):
    """The same relay on ROS 2 (rmw_zenoh's wire format, a node of its own on the router at
    ``endpoint``): it forwards each sample's CDR bytes as they came, and re-encodes only a corrupted one."""

    def __init__(self, arm: str, served: str, topics: tuple[str, ...] = STATE + COMMANDS,
                 endpoint: str = "tcp/127.0.0.1:7447", domain: int = 0):
        self.node = Node("vfi_teleop_faults", endpoint, domain)
        super().__init__(arm, served, topics)

    def _open(self, topic: str, src: str, dst: str) -> None:
        kind = ROS2_TYPES[topic]
        self._pubs[topic] = self.node.publisher_of(dst, kind)
        self.node.subscribe_to(src, kind, bytes, lambda data, topic=topic: self._receive(data, topic))

    def _send(self, topic: str, msg) -> None:
        self._pubs[topic].put(msg)

    def _corrupt(self, msg, how: str):
        return corrupted_cdr(msg, how)

    def _unregister(self) -> None:
        self.node.close()


def corrupted_cdr(data: bytes, how: str) -> bytes:
    """A sensor_msgs/JointState's CDR bytes with its first position NaN (``nan``) or its names wrong (``names``)."""
    r = _Reader(data)
    sec, nanosec = r.take("<iI", 8, 4)
    r.string()  # frame_id
    names = [r.string() for _ in range(r.count())]
    position, velocity = r.array("d", 8), r.array("d", 8)
    if how == "nan":
        position = [math.nan, *position[1:]]
    else:
        names = [f"not_{n}" for n in names] or ["not_a_joint"]
    return joint_state(sec * 1_000_000_000 + nanosec, names, position, velocity)


def stop(pid: int, group: bool = False) -> None:
    """SIGSTOP: the process (or its group) freezes; nothing it publishes arrives any more."""
    (os.killpg if group else os.kill)(pid, signal.SIGSTOP)


def resume(pid: int, group: bool = False) -> None:
    """SIGCONT after ``stop``."""
    (os.killpg if group else os.kill)(pid, signal.SIGCONT)


def kill(pid: int, group: bool = False) -> None:
    """SIGKILL: the process goes without a word (roscore: give its process group)."""
    (os.killpg if group else os.kill)(pid, signal.SIGKILL)


def kill_master(uri: str) -> int:
    """SIGKILL the ROS 1 master answering at ``uri`` (its pid from the master itself: roscore's
    launcher runs rosmaster outside its own process group); returns that pid."""
    pid = xmlrpc.client.ServerProxy(uri).getPid("/vfi_teleop_faults")[2]
    os.kill(pid, signal.SIGKILL)
    return pid


def terminate(proc, timeout: float = 20.0) -> None:
    """End a ``subprocess.Popen`` the way a lab would: SIGCONT (were it stopped), SIGTERM, and
    SIGKILL if it has not gone after ``timeout`` s."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGCONT)
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
