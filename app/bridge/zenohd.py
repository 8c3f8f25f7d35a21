"""A zenoh router for the ROS 2 transport where rmw_zenoh's ``rmw_zenohd`` is not installed:
``python -m app.bridge.zenohd [ENDPOINT]`` (default tcp/127.0.0.1:7447, rmw_zenohd's port on this
host only). eclipse-zenoh in router mode, no multicast scouting, gossip on (as rmw_zenohd): the
peers that connect to it learn of each other and link directly. Runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import json
import signal
import sys
import threading

from .ros2 import ZenohUnavailable, import_zenoh

DEFAULT = "tcp/127.0.0.1:7447"


def open_router(endpoint: str = DEFAULT):
    """A zenoh session in router mode listening on ``endpoint`` (close() it to stop)."""
    zenoh = import_zenoh()
    conf = zenoh.Config()
    try:
        conf.insert_json5("mode", '"router"')
        conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        return zenoh.open(conf)
    except Exception as exc:  # noqa: BLE001 - zenoh's ZError: a locator it cannot read or bind
        raise ZenohUnavailable(f"zenoh router on {endpoint!r}: {exc}") from None


def main(argv: list[str]) -> int:
    endpoint = argv[0] if argv else DEFAULT
    try:
        router = open_router(endpoint)
    except ZenohUnavailable as exc:
        print(f"zenohd: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"zenohd: routing on {endpoint} (zid {router.zid()})", flush=True)
    stop.wait()
    router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
