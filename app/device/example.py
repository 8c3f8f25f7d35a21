"""Drive a master from a simulated device and print the force it feels.

    vfi-teleop serve                                  # prints the operator link: .../console/default/?token=TOKEN
    python -m app.device.example --token TOKEN        # the left master of the start-up session

The simulated hand holds the left master's handle and moves it 160 mm (80 mm of the tool, at the
dVRK scene's motion scale 1/2) toward the right tool's shaft in 2 s, then holds: the left shaft
meets the right one and the force of eq. (7) pushes the hand back (in a session with beta = 0.01,
``/demo/dvrk_peg_transfer?beta=0.01``, the right tool does not yield and the force grows while the
hand pushes). Replies come every control period; round trips are measured from their echoed t.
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
    p.add_argument("--push", type=float, default=0.16, help="how far the hand moves (m)")
    p.add_argument("--direction", default="0.974,0.213,0.078",
                   help="the unit direction it moves along (master coordinates; the default points at the dVRK "
                   "scene's right shaft)")
    args = p.parse_args(argv)
    try:
        with DeviceClient(args.server, args.session, args.master, args.token) as dev:
            p0 = np.array(dev.hello["position"])
            u = np.array([float(x) for x in args.direction.split(",")])
            u /= np.linalg.norm(u)
            goal = lambda t: p0 + args.push * min(1.0, t / 2.0) * u  # noqa: E731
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
