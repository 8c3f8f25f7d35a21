"""Starting and stopping a bridge next to a served session (``vfi-teleop crtk ros1|ros2``)."""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable

from .core import DEFAULT_RATE, Bridge
from .images import DEFAULT_NS, ImagePublisher

TRANSPORTS = ("ros1", "ros2")


RMWS = ("zenoh", "dds")


def make_transport(name: str, node: str = "vfi_teleop", rmw: str = "zenoh", endpoint: str = "tcp/127.0.0.1:7447",
                   domain: int = 0):
    """The transport ``name`` (ROS 2: over ``rmw``), RosUnavailable / ZenohUnavailable / DdsUnavailable when
    its libraries are missing; ``endpoint``: the zenoh router (zenoh only)."""
    if name == "ros1":
        from .ros1 import Ros1Transport

        return Ros1Transport(node)
    if name == "ros2" and rmw == "zenoh":
        from .ros2 import Ros2Transport

        return Ros2Transport(node, endpoint, domain)
    if name == "ros2" and rmw == "dds":
        from .dds import DdsTransport

        return DdsTransport(node, domain)
    if name == "ros2":
        raise ValueError(f"--rmw {rmw!r}; allowed: {', '.join(RMWS)}")
    raise ValueError(f"transport {name!r}; allowed: {', '.join(TRANSPORTS)}")


def _say(line: str) -> None:
    print(f"vfi-teleop crtk: {line}", file=sys.stderr, flush=True)


class BridgeThread:
    """A bridge in a thread of the server: ``stop()`` ends it and closes its transport. ``image_rate``
    > 0: the endoscope's images too, under ``image_ns`` (``images``: in a thread of their own)."""

    def __init__(self, transport, lookup: Callable[[], object | None], session_id: str,
                 mapping: dict[str, str] | None = None, rate: float = DEFAULT_RATE,
                 say: Callable[[str], None] = _say, image_rate: float = 0.0, image_ns: str = DEFAULT_NS):
        self.transport, self.say = transport, say
        self.bridge = Bridge(transport, lookup, session_id, mapping, rate, say)
        self.images = ImagePublisher(transport, lambda: self.bridge.loop, image_rate, image_ns, say)
        self.ended: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"bridge-{transport.name}", daemon=True)
        self._image_thread = threading.Thread(target=self.images.run, args=(self._stop,), daemon=True,
                                              name=f"bridge-{transport.name}-images")

    def start(self) -> BridgeThread:
        self._thread.start()
        if self.images.rate > 0:
            self._image_thread.start()
        return self

    def _run(self) -> None:
        try:
            self.ended = self.bridge.run(self._stop)
        except Exception as exc:  # noqa: BLE001 - say it in one line; the server goes on
            self.ended = f"the bridge failed: {type(exc).__name__}: {exc}"
        if self.ended != "stopped":
            self.say(f"{self.ended}; the bridge stopped (the server goes on)")

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        if self._image_thread.is_alive():
            self._image_thread.join(5.0)
        try:
            self.transport.close()
        except Exception:  # noqa: BLE001 - closing a transport whose peer is gone
            pass
