"""Drive a master from a simulated device and print the force it feels.

    vfi-teleop serve                                  # prints the operator link: .../console/default/?token=TOKEN
    python -m app.device.example --token TOKEN        # the left master of the start-up session

The simulated hand holds the left master's handle and moves it 40 mm toward +x (the right
tool) in 2 s, then holds: on the dVRK scene the left shaft meets the right one and the force
of eq. (7) pushes the hand back (with --beta 0.01 the right tool does not yield: the force
grows). Replies come every control period; the round trips are measured from their echoed t.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .client import DeviceClient, DeviceError
from .simulated import stream


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.device.example", description=__doc__.split("\n\n")[0])
    p.add_argument("--server", default="http://127.0.0.1:8080", help="the server's base URL")
    p.add_argument("--session", default="default", help="session id (default: the start-up session)")
    p.add_argument("--master", default="left", help="master name")
    p.add_argument("--token", required=True, help="the session's operator token (the ?token= of its console link)")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--push", type=float, default=0.04, help="how far the hand moves along +x (m)")
    args = p.parse_args(argv)
    try:
        with DeviceClient(args.server, args.session, args.master, args.token) as dev:
            p0 = np.array(dev.hello["position"])
            goal = lambda t: p0 + [args.push * min(1.0, t / 2.0), 0.0, 0.0]  # noqa: E731
            out = stream(dev, goal, args.seconds)
            last = dev.latest
    except DeviceError as exc:
        print(f"app.device.example: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({**out, "last": None if last is None else {"state": last.state, "force": last.force,
                                                                "active": last.active}}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
