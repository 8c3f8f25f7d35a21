"""The `vfi-teleop` command line."""

from __future__ import annotations

import argparse
import math
import sys


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _image_rate(text: str) -> float:
    from .bridge.images import check_rate

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of Hz, got {text!r}") from None
    try:
        return check_rate(v)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--image-rate: ")) from None


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vfi-teleop",
        description="Teleoperation of surgical robots in constrained workspaces "
        "(vector field inequalities; Marinho et al., ICRA 2019).",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    _bench_parser(sub)
    s = sub.add_parser("serve", help="run the console, the HTTP API (/docs) and the landing page")
    _serve_options(s)
    k = sub.add_parser("crtk", help="serve a session and bridge it to ROS: the dVRK's CRTK topics for its robots "
                       "(PSM1, ...) and masters (MTML, MTMR), over ROS 1 or ROS 2 (rmw_zenoh, or DDS)")
    k.add_argument("transport", choices=["ros1", "ros2", "msgs-path"],
                   help="ros1: a ROS 1 master (ROS_MASTER_URI); ros2: ROS 2, over rmw_zenoh's wire format (a zenoh "
                   "router, --zenoh) or DDS (--rmw dds); msgs-path: print the folder of the ROS 1 crtk_msgs for a "
                   "client's PYTHONPATH")
    k.add_argument("--session", default="default", metavar="ID",
                   help="the id of the session served and bridged (default: default)")
    k.add_argument("--map", default=None, metavar="NAME=NS,...",
                   help="CRTK namespaces of the scene's robots and masters, e.g. psm_left=PSM1,left=MTML "
                   "(default: robots PSM1, PSM2, ... in scene order; masters MTML/MTMR by their names)")
    k.add_argument("--rate", type=float, default=200.0, metavar="HZ",
                   help="publish rate of measured_js, measured_cp, setpoint_*, jaw, servo_cf and constraints "
                   "(default 200; at most the control rate)")
    k.add_argument("--image-rate", type=_image_rate, default=30.0, metavar="HZ",
                   help="rate of the endoscope's image_raw/compressed and camera_info (default 30, at most 60; "
                   "0: no images)")
    k.add_argument("--image-ns", default="endoscope", metavar="RIG",
                   help="the images' namespace, as the dVRK's video pipeline's rig: /RIG/left/image_raw/compressed, "
                   "/RIG/left/camera_info (default endoscope)")
    k.add_argument("--node", default="vfi_teleop", help="the ROS node name (default vfi_teleop)")
    k.add_argument("--rmw", choices=["zenoh", "dds"], default="zenoh",
                   help="ros2: the middleware's wire format: zenoh (rmw_zenoh_cpp's, through a zenoh router; default) "
                   "or dds (ROS 2's default middleware, as rmw_cyclonedds_cpp maps a node onto DDS; Cyclone DDS, "
                   "this machine only unless CYCLONEDDS_URI says otherwise)")
    k.add_argument("--zenoh", default="tcp/127.0.0.1:7447", metavar="ENDPOINT",
                   help="ros2: the zenoh router to connect to (default tcp/127.0.0.1:7447, rmw_zenoh's)")
    k.add_argument("--domain", type=int, default=0, metavar="ID", help="ros2: the ROS_DOMAIN_ID (default 0)")
    _serve_options(k)
    _teleop_parser(sub)
    sc = sub.add_parser("scenes", help="list the scenes: id, title, description (and why one is unavailable)")
    sc.add_argument("--scenes-dir", action="append", default=[], metavar="DIR", help="also list the scenes of DIR")
    c = sub.add_parser("check", help="validate a scene file without serving it (exit 1 and file:key: problem lines "
                       "if it is bad; a summary if it is good)")
    c.add_argument("path", metavar="PATH.toml", help="the scene file")
    e = sub.add_parser("experiment", help="reproduce the paper's experiments in simulation (Sec. V)")
    e.add_argument("name", choices=["dvrk-beta", "infant"], help="dvrk-beta: Sec. V-A; infant: Sec. V-B")
    e.add_argument("--json", action="store_true", help="print the results as one JSON object")
    e.add_argument("--out", default=None, help="write CSV time series and PNG plots into this folder")
    r = sub.add_parser("replay", help="serve a recording (.mcap) in the console on a timeline, or --check it")
    r.add_argument("path", metavar="FILE.mcap", help="a recording (GET /api/sessions/{id}/recordings/{rid})")
    r.add_argument("--check", action="store_true", help="re-simulate from the input log and compare with the "
                   "recorded channels: exit 0 when bit for bit the same, 1 with the first difference")
    r.add_argument("--host", default="127.0.0.1", help="address of the replay console (default 127.0.0.1)")
    r.add_argument("--port", type=_port, default=8090, help="port of the replay console (default 8090)")
    x = sub.add_parser("export", help="write a recording's channels as CSV files (one per channel), or recordings "
                       "as a LeRobot dataset (one episode each)")
    x.add_argument("path", metavar="FILE.mcap", nargs="+",
                   help="an MCAP file (a recording of ours, or any ROS 2 MCAP); with --lerobot one or more recordings")
    to = x.add_mutually_exclusive_group(required=True)
    to.add_argument("--csv", metavar="DIR", help="the folder for the CSV files")
    to.add_argument("--lerobot", metavar="DIR", help="a new folder for a LeRobot dataset (format v3.0) of the "
                    "recordings")
    x.add_argument("--task", default=None, help="with --lerobot: the episodes' task text (default: from the "
                   "recording: the experiment, or the scene)")
    x.add_argument("--fps", type=_positive_int, default=None, help="with --lerobot: frames a second, each the last "
                   "recorded period at or before its time (default 30 with a scene camera's videos, else every "
                   "recorded period)")
    w = sub.add_parser("sweep", help="a parameter study: every point of SPEC.toml's grid (and random samples) as a "
                       "Ray task; a results table (Parquet, CSV) and plots")
    w.add_argument("path", metavar="SPEC.toml", help="the sweep file (see README, Learning and studies)")
    w.add_argument("--address", default=None, help="an existing Ray cluster (e.g. ray://head:10001 or auto); "
                   "default: start Ray on this machine")
    w.add_argument("--out", default=None, metavar="DIR", help="the folder for the results (default sweep_NAME)")
    w.add_argument("--cpus", type=_positive_int, default=None, help="without --address: CPUs Ray may use here "
                   "(default all)")
    return p


def _teleop_parser(sub) -> None:
    """``teleop ros1|ros2``: serve a session whose robots and masters are real CRTK arms and devices."""
    t = sub.add_parser("teleop", help="serve a session whose robots are real CRTK arms (a dVRK's PSMs) and whose "
                       "masters are real devices (MTMs, a Touch): measured_js in, servo_jp out, through the QP")
    t.add_argument("transport", choices=["ros1", "ros2"], help="ros1: a ROS 1 master (ROS_MASTER_URI); ros2: "
                   "rmw_zenoh's wire format, through a zenoh router (--zenoh)")
    t.add_argument("--arm", action="append", default=[], metavar="ROBOT=NS",
                   help="a robot of the scene that is a remote arm, e.g. psm_left=PSM1 (repeatable)")
    t.add_argument("--master", action="append", default=[], metavar="MASTER=NS[:DEVICE]",
                   help="a master of the scene that is a remote device, e.g. left=MTML or left=Touch:touch "
                   "(device classes: mtm, touch, touch_x, force_dimension; default mtm; repeatable)")
    t.add_argument("--stale-after", type=_positive_float, default=None, metavar="S",
                   help="an arm holds when its last measured_js is older than this (s; default 0.05)")
    t.add_argument("--state-timeout", type=_timeout, default=2.5, metavar="S|none",
                   help="an arm holds when its operating_state has not arrived for S s (default 2.5); none for an "
                   "arm that publishes it only on change, as the dVRK does")
    t.add_argument("--rate", type=_positive_float, default=250.0, metavar="HZ",
                   help="servo_jp and servo_cf between measurements (default 250; a setpoint computed from a new "
                   "measurement is sent at once)")
    t.add_argument("--session", default="default", metavar="ID", help="the served session's id (default: default)")
    t.add_argument("--node", default=None, help="ros1: the ROS node name (default vfi_teleop_remote_PID)")
    t.add_argument("--zenoh", default="tcp/127.0.0.1:7447", metavar="ENDPOINT",
                   help="ros2: the zenoh router to connect to (default tcp/127.0.0.1:7447, rmw_zenoh's)")
    t.add_argument("--domain", type=int, default=0, metavar="ID", help="ros2: the ROS_DOMAIN_ID (default 0)")
    _serve_options(t)


def _timeout(text: str) -> float | None:
    return None if text.strip().lower() == "none" else _positive_float(text)


def _bench_parser(sub) -> None:
    """``bench MODE``: a subcommand per benchmark, each with only its own options and defaults."""
    b = sub.add_parser("bench", help="benchmarks: control steps, periods, the served console, recording, the device "
                       "stream, admission, supervision, the ROS bridge; `bench report` writes BENCHMARKS.md")
    modes = b.add_subparsers(dest="mode", metavar="MODE", required=True)
    m = modes.add_parser("step", help="time full control steps (median / p90 / p99 in us)")
    m.add_argument("--steps", type=_positive_int, default=5000, help="control steps to time (default 5000)")
    m.add_argument("--solver", default="daqp",
                   help="QP backend: daqp (default), gi (ours, compiled), piqp, or any qpsolvers solver; "
                   "a comma-separated list runs an A/B comparison")
    m.add_argument("--scene", default=None, help="a scene's full step (default: the built-in dVRK-shaped problem)")
    m.add_argument("--json", action="store_true", help="print one JSON object per solver")
    m = modes.add_parser("period", help="what a control period costs: the compiled built-in step, a scene's "
                         "Session.step and period_row in the same run and their ratio, and N = 2..8 coupled PSMs")
    m.add_argument("--steps", type=_positive_int, default=5000, help="control periods to time (default 5000)")
    _bench_scene(m)
    m = modes.add_parser("serve", help="the served console: control periods on time, render rates and "
                         "gizmo-to-robot latency with websocket clients through the server's port")
    _bench_scene(m)
    _bench_seconds(m, 10)
    m.add_argument("--clients", type=_positive_int, default=4, help="websocket clients, the first the operator "
                   "dragging at 20 Hz, the others watchers (default 4)")
    m = modes.add_parser("record", help="recording: control periods on time without and while recording every "
                         "period as MCAP, file size per minute, the recorder's CPU, bit-for-bit check")
    _bench_scene(m)
    _bench_seconds(m, 10)
    m = modes.add_parser("device", help="the device stream: a simulated device streams the first master through "
                         "the server's websocket; samples applied, round trip median and p99, force update rate")
    _bench_scene(m)
    _bench_seconds(m, 10)
    m.add_argument("--rate", type=_positive_float, default=1000.0, metavar="HZ",
                   help="samples a second (default 1000)")
    m.add_argument("--full", action="store_true", help="the session's operator console and a watcher open and a "
                   "recording of every period meanwhile, as in use")
    m = modes.add_parser("capacity", help="admission: serve as `serve` does, add realtime sessions one at a time "
                         "until the server refuses one; periods on time and API latencies at each count")
    _bench_scene(m)
    _bench_seconds(m, 10, "at each count")
    m = modes.add_parser("restart", help="supervision: SIGKILL a realtime session's control process (and its fork "
                         "server first), the seconds until it runs again (median, max over 5 each)")
    _bench_scene(m)
    m = modes.add_parser("crtk", help="the ROS bridge: a client streams servo_cp to PSM1; commands applied, "
                         "servo_cp to measured_cp latency, publish rates, control periods on time")
    m.add_argument("transport", choices=["ros1", "ros2", "dds"], help="ros1: rospy through a real roscore; ros2: "
                   "zenoh-ros2-sdk through a zenoh router; dds: ROS 2 on DDS (crtk ros2 --rmw dds), a Cyclone DDS "
                   "client")
    _bench_seconds(m, 10)
    m.add_argument("--rate", type=_positive_float, default=500.0, metavar="HZ",
                   help="servo_cp commands a second, and the bridge's publish rate (default 500)")
    m = modes.add_parser("report", help="run every benchmark and write the markdown report FILE "
                         "(make bench: BENCHMARKS.md)")
    m.add_argument("file", metavar="FILE", help="the report, e.g. BENCHMARKS.md")
    m.add_argument("--section", action="append", default=None, metavar="NAME",
                   help="run only this section (e.g. device_stream; repeatable) and replace it in FILE")


def _bench_scene(m: argparse.ArgumentParser) -> None:
    m.add_argument("--scene", default=None, help="the scene (an id; default dvrk_peg_transfer)")


def _bench_seconds(m: argparse.ArgumentParser, default: int, when: str = "") -> None:
    m.add_argument("--seconds", type=_positive_float, default=float(default), metavar="S",
                   help=f"how long to measure{' ' + when if when else ''} (s; default {default})")


def _serve_options(s: argparse.ArgumentParser) -> None:
    """The options of ``serve`` (also those of ``crtk``, which serves too)."""
    s.add_argument("--scene", default=None, help="scene of the start-up session: an id (default dvrk_peg_transfer; "
                   "see `vfi-teleop scenes`) or a scene file PATH.toml")
    s.add_argument("--scenes-dir", action="append", default=[], metavar="DIR",
                   help="add every *.toml of DIR to the scene list (repeatable)")
    s.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1, this machine only)")
    s.add_argument("--port", type=_port, default=8080, help="the one port of the API, the landing page and "
                   "every console (default 8080)")
    s.add_argument("--root-path", type=_root_path, default="", metavar="/PREFIX",
                   help="serve every page and link below /PREFIX, behind a reverse proxy (with or without "
                   "stripping the prefix)")
    s.add_argument("--certfile", default=None, help="TLS certificate (PEM): serve https and wss")
    s.add_argument("--keyfile", default=None, help="the certificate's private key (PEM)")
    s.add_argument("--sessions-per-minute", type=_positive_int, default=30, metavar="N",
                   help="new sessions one client address may open a minute (API, demo and share links; "
                   "default 30)")
    s.add_argument("--recordings-dir", default=None, metavar="DIR",
                   help="where sessions' MCAP recordings are kept (default ~/.local/share/vfi-teleop/recordings, "
                   "or $VFI_TELEOP_DATA_DIR/recordings)")
    s.add_argument("--recording-max-mb", type=_positive_int, default=1024, metavar="MB",
                   help="a recording stops at this size (default 1024 MiB)")
    s.add_argument("--recordings-max-mb", type=_positive_int, default=10240, metavar="MB",
                   help="recordings stop, and none starts, once the folder holds this much (default 10240 MiB)")
    s.add_argument("--max-realtime", type=_positive_int, default=None, metavar="N",
                   help="realtime sessions at most (default: as many as this machine holds on time, measured at "
                   "start from the control loops' load; see README); stepped sessions are not counted")
    s.add_argument("--max-sessions", type=_positive_int, default=None, metavar="N",
                   help="live sessions at most, realtime or stepped (default: as many as half the memory available "
                   "at start holds, 64 MiB a session; see README)")


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"must be in [0, 65535], got {v}")
    return v


def _root_path(text: str) -> str:
    text = text.strip().rstrip("/")
    if text and (not text.startswith("/") or any(c in text for c in "?#% ")):
        raise argparse.ArgumentTypeError(f"expected a path like /teleop, got {text!r}")
    return text


def _console_factory():
    """The viser console, or None (an API-only server) when it cannot be imported."""
    try:
        from .console import Console
    except ImportError as exc:
        print(f"vfi-teleop serve: console not available ({exc}); serving the API only", file=sys.stderr)
        return None
    return Console


def _catalog(dirs: list[str], scene: str | None = None) -> str | None:
    """Add the scene folders and a scene file to the catalog; the start-up scene's id.

    ``scene`` is an id or a path (a file is added); None means the default scene.
    """
    from pathlib import Path

    from .sim.scene import CATALOG

    for d in dirs:
        CATALOG.add_dir(d)
    if scene is not None and (scene.endswith(".toml") or Path(scene).is_file()):
        return CATALOG.add_file(scene)
    return scene


def _serve(args, session_id: str = "default", alongside=None) -> int:
    from .service.recordings import RecordingStore
    from .service.serve import ServeError, serve
    from .sim.errors import SceneError
    from .sim.scene import DEFAULT_SCENE
    from .web.app import create_app

    try:
        scene = _catalog(args.scenes_dir, args.scene)
    except SceneError as exc:
        print(f"vfi-teleop serve: {exc}", file=sys.stderr)
        return 2
    try:
        return serve(create_app, _console_factory(), scene or DEFAULT_SCENE, host=args.host, port=args.port,
                     root_path=args.root_path, certfile=args.certfile, keyfile=args.keyfile,
                     app_options={"sessions_per_minute": args.sessions_per_minute},
                     recordings=RecordingStore(args.recordings_dir, args.recording_max_mb * 2**20,
                                               args.recordings_max_mb * 2**20),
                     max_realtime=args.max_realtime, max_sessions=args.max_sessions, session_id=session_id,
                     alongside=alongside)
    except ServeError as exc:
        print(f"vfi-teleop serve: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0


def _crtk(args) -> int:
    """``vfi-teleop crtk ros1|ros2``: serve, and bridge the start-up session to ROS."""
    from .bridge.run import BridgeThread, make_transport

    if args.transport == "msgs-path":
        from .bridge.debian import PACKAGES

        print(PACKAGES)
        return 0
    from .bridge.naming import parse_map

    mapping = parse_map(args.map)
    options = {"rmw": args.rmw, "endpoint": args.zenoh, "domain": args.domain} if args.transport == "ros2" else {}
    transport = make_transport(args.transport, args.node, **options)  # fails at once when ROS is missing

    def alongside(registry, live):
        def lookup(sid=live.id):
            found = registry.peek(sid)
            return None if found is None else found.loop
        return BridgeThread(transport, lookup, live.id, mapping, args.rate, image_rate=args.image_rate,
                            image_ns=args.image_ns).start().stop

    try:
        return _serve(args, args.session, alongside)
    finally:
        transport.close()


def _teleop(args) -> int:
    """``vfi-teleop teleop ros1|ros2``: serve the session and put its remote arms and masters behind its QP."""
    from .bridge.remote.teleop import run_teleop
    from .sim.errors import SceneError
    from .sim.scene import DEFAULT_SCENE, load_scene

    try:
        scene = load_scene(_catalog(args.scenes_dir, args.scene) or DEFAULT_SCENE)
    except SceneError as exc:
        print(f"vfi-teleop teleop: {exc}", file=sys.stderr)
        return 2
    args.scene, args.scenes_dir = scene.id, []  # in the catalog now: serve finds it by its id
    return run_teleop(args, _serve, scene)


def _scenes(args) -> int:
    from .sim.scene import scene_entries

    _catalog(args.scenes_dir)
    for e in scene_entries():
        first = e.description.split(". ")[0].rstrip(".") + "." if e.description else ""
        print(f"{e.id:<24} {e.title}\n{'':<24} {first}")
        if not e.available:
            print(f"{'':<24} UNAVAILABLE: {e.problem.splitlines()[0]}")
            if e.install:
                print(f"{'':<24} to make it available: {e.install}")
    return 0


def _check(args) -> int:
    from .sim.check import check_scene

    result = check_scene(args.path)
    for line in result.problems:
        print(line)
    for line in result.summary + result.warnings:
        print(line)
    if result.ok:
        print(f"{args.path}: ok" + (f" ({len(result.warnings)} warning(s))" if result.warnings else ""))
    return 0 if result.ok else 1


def _replay_or_export(args) -> int:
    from .tools.replay_cli import run

    return run(args)


def _experiment(args) -> int:
    from .tools.experiment_cli import run

    return run(args.name, args.json, args.out)


def _sweep(args) -> int:
    from .tools.sweep_tasks import run

    return run(args)


def _bench(args) -> int:
    from .tools.bench_cli import run

    return run(args)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return {"bench": _bench, "serve": _serve, "crtk": _crtk, "teleop": _teleop, "scenes": _scenes,
                "experiment": _experiment, "check": _check, "replay": _replay_or_export,
                "export": _replay_or_export, "sweep": _sweep}[args.command](args)
    except (ValueError, OSError) as exc:
        print(f"vfi-teleop {args.command}: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # ROS, zenoh or Cyclone DDS missing or unreachable: what to install or start
        if type(exc).__name__ not in ("RosUnavailable", "ZenohUnavailable", "DdsUnavailable"):
            raise
        print(f"vfi-teleop {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
