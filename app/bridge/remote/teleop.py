"""``vfi-teleop teleop ros1|ros2``: serve a session whose remote arms and masters are linked (``link``).

The arguments are checked against the scene before anything starts (``spec``: ValueError naming the
argument; exit 2). The start-up session's loop gets a ``RemoteLink`` once the server has made it; the
link is the session's ``remote`` (``LiveSession.remote``), which the console and the API show. On
stop the link prints its measurement-to-command latency and closes (the arms hold their last setpoint:
README "Real arms behind the QP").
"""

from __future__ import annotations

import importlib.util
import os
import sys

from .claims import ArmClaimed
from .gate import STALE_AFTER
from .link import RemoteLink, take_claims
from .spec import parse_arms, parse_masters


def _say(line: str) -> None:
    print(f"vfi-teleop teleop: {line}", file=sys.stderr, flush=True)


def _transport(name: str, node: str) -> None:
    """Fail at once when the transport cannot work: ROS 1 missing, or no ROS 2 link built."""
    if importlib.util.find_spec(f"{__package__}.{name}") is None:
        raise ValueError(f"teleop {name}: this install has no app.bridge.remote.{name}; allowed: ros1, ros2")
    if name == "ros1":
        from .ros1 import ros1_node

        ros1_node(node)


def latency_line(figures: dict) -> str:
    if not figures.get("samples"):
        return "measured_js -> servo_jp: no command was computed from a measurement"
    return (f"measured_js -> servo_jp over {figures['samples']} measurements: received to sent median "
            f"{1e3 * figures['path_median']:.3f} ms, p99 {1e3 * figures['path_p99']:.3f} ms; header stamp to "
            f"sent median {1e3 * figures['stamp_median']:.3f} ms, p99 {1e3 * figures['stamp_p99']:.3f} ms")


def run_teleop(args, serve, scene) -> int:
    """Check ``args`` against ``scene``, then ``serve(args, session_id, alongside)`` with the link."""
    arms, masters = parse_arms(args.arm, scene), parse_masters(args.master, scene)
    if not arms and not masters:
        raise ValueError(f"--arm: give at least one remote arm (or --master), e.g. --arm "
                         f"{scene.robots[0].name}=PSM1; allowed robots: {', '.join(r.name for r in scene.robots)}")
    try:
        claims = take_claims(args.transport, arms, args.session)  # before any ROS call: a node name is one per graph
    except ArmClaimed as exc:
        _say(str(exc))
        return 2
    _transport(args.transport, args.node or f"vfi_teleop_remote_{os.getpid()}")
    stale = STALE_AFTER if args.stale_after is None else args.stale_after

    options = {"endpoint": args.zenoh, "domain": args.domain} if args.transport == "ros2" else {}

    def alongside(registry, live):
        link = RemoteLink(live.loop, args.transport, arms, masters, stale, live.id, claims, say=_say,
                          state_timeout=args.state_timeout, send_rate=args.rate, options=options).connect()
        live.remote = link
        for st in link.statuses():
            _say(f"{st.kind} {st.name} linked to {st.transport} {st.namespace}"
                 f"{'' if st.holding is None else f' (holding: {st.holding})'}")

        def stop() -> None:
            live.remote = None
            _say(latency_line(link.latency_figures()))
            link.close()
        return stop

    try:
        return serve(args, args.session, alongside)
    finally:
        for c in claims:
            c.release()
