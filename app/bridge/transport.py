"""What the bridge needs from a ROS transport (``ros1``, ``ros2``): one explicit interface.

A transport publishes and subscribes the bridge's message kinds. Each kind is one ROS type
(``ros2_msgs.KINDS``; in ROS 1 the same-named types of std_msgs, geometry_msgs, sensor_msgs,
crtk_msgs and vfi_teleop_msgs). A transport turns the values of a kind into its message and a
received message into a dict; each keeps a table from kind to its function (no name is built
at run time):

    kind             publish(...) takes                                callback gets
    joint_state      stamp_ns, names, position, velocity                {"position": [...]}
    pose             stamp_ns, frame, position (m), wxyz                {"frame", "position", "wxyz", "stamp"}
    wrench           stamp_ns, frame, force (N)                         -
    string           text                                               -
    string_stamped   -                                                  {"string"}
    operating_state  stamp_ns, state, homed, busy                       -
    constraints      stamp_ns, [(id, kind, enabled, d, d_safe, viol.)]  -
    compressed_image stamp_ns, frame, format, data (bytes)               -
    camera_info      stamp_ns, frame, info (render.intrinsics.CameraInfo) -
    joy              stamp_ns, buttons                                  {"buttons": [...]}
    bool             value                                              {"data": bool}
    twist            stamp_ns, frame, v (m/s), w (rad/s)                -
    float64          value                                              {"data": float}
    float64_array    rows, columns, values (row major)                  {"data": [...]}
    quaternion       stamp_ns, frame, wxyz                              -
    empty            -                                                  {}

(joint_state's dict has "effort" too; string's, received, {"data": text}; wrench's {"frame", "force",
"torque"}.) Services (``service``): forward_kinematics gets {"jp"} and returns {"position", "wxyz",
"result", "message"}; inverse_kinematics gets {"jp", "position", "wxyz"} and returns {"jp", "result",
"message"}. A transport without every kind has ``carries(way, kind)`` (the bridge opens only those it carries).
"""

from __future__ import annotations

import queue
from collections.abc import Callable
from typing import Literal, Protocol

PublishedKind = Literal["joint_state", "pose", "wrench", "string", "operating_state", "constraints", "joy", "bool",
                        "twist", "float64", "float64_array", "quaternion", "compressed_image", "camera_info"]
ReceivedKind = Literal["joint_state", "pose", "string_stamped", "joy", "bool", "float64", "float64_array", "string",
                       "empty", "wrench"]
ServiceKind = Literal["forward_kinematics", "inverse_kinematics"]
PUBLISHED: tuple[str, ...] = PublishedKind.__args__
"""The kinds a transport publishes (the module docstring: what each takes)."""
RECEIVED: tuple[str, ...] = ReceivedKind.__args__
"""The kinds a transport subscribes to (the module docstring: what each callback gets)."""
SERVICES: tuple[str, ...] = ServiceKind.__args__
"""The services a transport serves."""


class Transport(Protocol):
    """A ROS node the bridge publishes and subscribes through (``Ros1Transport``, ``Ros2Transport``)."""

    name: str  # "ros1" or "ros2"

    def publisher(self, topic: str, kind: PublishedKind, latch: bool = False) -> Callable[..., None]:
        """A publisher of ``kind`` on ``topic``: a function of the kind's values (module docstring)
        that sends one message; ``latch``: a late subscriber gets the last one (where the
        transport can)."""
        ...

    def subscribe(self, topic: str, kind: ReceivedKind, callback: Callable[[dict], None], depth: int = 10) -> None:
        """Call ``callback`` with each message of ``kind`` received on ``topic``, as the kind's
        dict (module docstring), one at a time, in a thread of the transport's; a message it
        cannot read is dropped; ``depth``: messages kept while the callback runs (1: the newest
        replaces the one waiting)."""
        ...

    def service(self, name: str, kind: ServiceKind, handler: Callable[[dict], dict]) -> None:
        """Serve ``name``: ``handler`` gets each request as the kind's dict and returns the response's."""
        ...

    def now_ns(self) -> int:
        """The transport's clock (ns): header stamps."""
        ...

    def events(self) -> list[str]:
        """What happened to the connection (a master or router gone or back) since the last call."""
        ...

    def reset(self) -> None:
        """Close every publisher and subscription (the bridge opens them again on re-attach)."""
        ...

    def close(self) -> None:
        """``reset``, and leave the ROS graph."""
        ...


def drain(q: queue.SimpleQueue) -> list:
    """Everything in ``q`` now, in order (a transport's ``events``)."""
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out
