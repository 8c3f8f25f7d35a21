"""Benchmark of the ROS bridge (``vfi-teleop bench crtk ros1|ros2|dds``).

A client streams servo_cp at 500 Hz for 10 s to a served session's PSM1, through a real
roscore (ros1), a zenoh router (ros2: ``app.bridge.zenohd`` in a process of its own, the
client zenoh-ros2-sdk's, ``crtk_ros2_client.py``, as a ROS 2 script without ROS 2 runs), or
DDS (dds: the bridge as ``crtk ros2 --rmw dds``, the client a Cyclone DDS participant,
``crtk_dds_client.py``, as a ROS 2 node on rmw_cyclonedds would be).

The session runs as ``vfi-teleop crtk ros1`` runs it (the control loop in a supervised process
of its own, the bridge in the server's process publishing at ``publish_rate``); the client is
``crtk_stream_client.py`` under Debian's /usr/bin/python3, as crtk_python_client runs. Reported:
commands handed to the session (of those sent), commands whose setpoint_cp came back; the
latency from a servo_cp to the setpoint_cp equal to it and to the measured_cp of that same
period (median, p99, ms); the rates at which measured_js, measured_cp and servo_cf arrived; the
control loop's periods on time. Not a test: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import xmlrpc.client
from pathlib import Path

import numpy as np

CLIENT = Path(__file__).with_name("crtk_stream_client.py")
ROS2_CLIENT = Path(__file__).with_name("crtk_ros2_client.py")
DDS_CLIENT = Path(__file__).with_name("crtk_dds_client.py")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _up(uri: str) -> bool:
    try:
        xmlrpc.client.ServerProxy(uri).getPid("/bench")
        return True
    except OSError:
        return False


def _wait(check, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not check():
        if time.monotonic() > end:
            raise RuntimeError(what)
        time.sleep(0.1)


def _ms(values: list[float]) -> dict:
    a = np.asarray(values) * 1e3
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "samples": int(a.size)} if a.size else \
        {"median": float("nan"), "p99": float("nan"), "samples": 0}


def bench_crtk(transport: str = "ros1", seconds: float = 10.0, rate: float = 500.0, publish_rate: float = 500.0,
               scene: str = "dvrk_peg_transfer") -> dict:
    if transport == "ros2":
        return _bench_ros2(seconds, rate, publish_rate, scene)
    if transport == "dds":
        return _bench_dds(seconds, rate, publish_rate, scene)
    if transport != "ros1":
        raise ValueError(f"--crtk {transport}: allowed: ros1, ros2, dds")
    if shutil.which("roscore") is None:
        raise RuntimeError("roscore is missing: apt-get install ros-core python3-rospy")
    home = tempfile.mkdtemp(prefix="vfi-bench-ros-")
    port = _free_port()
    uri = f"http://127.0.0.1:{port}"
    os.environ.update(ROS_MASTER_URI=uri, ROS_HOME=home)
    core = subprocess.Popen(["roscore", "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        _wait(lambda: _up(uri), 30, "roscore did not start")
        return _run(uri, home, seconds, rate, publish_rate, scene)
    finally:
        os.killpg(core.pid, signal.SIGINT)
        core.wait(15)
        shutil.rmtree(home, ignore_errors=True)


def _run(uri: str, home: str, seconds: float, rate: float, publish_rate: float, scene: str) -> dict:
    from ..bridge.debian import PACKAGES

    env = {**os.environ, "PYTHONPATH": str(PACKAGES)}
    command = ["/usr/bin/python3", str(CLIENT), "PSM1", "MTML", str(rate), str(seconds)]
    return _measure("ros1", {}, command, env, seconds, rate, publish_rate, scene)


def _bench_ros2(seconds: float, rate: float, publish_rate: float, scene: str) -> dict:
    import sys

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    root = Path(__file__).resolve().parents[2]
    router = subprocess.Popen([sys.executable, "-m", "app.bridge.zenohd", endpoint], cwd=root, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        if "routing on" not in router.stdout.readline():
            raise RuntimeError(f"the zenoh router on {endpoint} did not start")
        command = [sys.executable, str(ROS2_CLIENT), "stream", endpoint.rsplit(":", 1)[1], "PSM1",
                   json.dumps({"rate": rate, "seconds": seconds})]
        return _measure("ros2", {"endpoint": endpoint}, command, dict(os.environ), seconds, rate, publish_rate, scene)
    finally:
        router.terminate()
        router.wait(15)


def _bench_dds(seconds: float, rate: float, publish_rate: float, scene: str) -> dict:
    import random
    import sys

    from .crtk_dds_client import LOCALHOST

    domain = random.Random().randrange(100, 200)
    command = [sys.executable, str(DDS_CLIENT), "stream", str(domain), "PSM1",
               json.dumps({"rate": rate, "seconds": seconds})]
    out = _measure("ros2", {"rmw": "dds", "domain": domain}, command, {**os.environ, "CYCLONEDDS_URI": LOCALHOST},
                   seconds, rate, publish_rate, scene)
    return {**out, "transport": "dds"}


def _measure(transport_name: str, options: dict, command: list[str], env: dict, seconds: float, rate: float,
             publish_rate: float, scene: str) -> dict:
    """A served session bridged on ``transport_name``; ``command`` streams servo_cp and prints what it saw."""
    from ..bridge.run import BridgeThread, make_transport
    from ..service.registry import Registry
    from ..service.serve import warm_up

    warm_up([scene])
    reg = Registry(control_process=True)
    transport = make_transport(transport_name, "vfi_teleop_bench", **options)
    bridge = None
    try:
        live = reg.create(scene, realtime=True, session_id="bench")
        bridge = BridgeThread(transport, lambda: live.loop, "bench", rate=publish_rate, say=lambda _: None).start()
        time.sleep(2.0)
        before = live.loop.stats()
        run = subprocess.run(command, env=env, capture_output=True, text=True, timeout=seconds + 120)
        after = live.loop.stats()
        out = json.loads(run.stdout.splitlines()[-1])
        if "failed" in out:
            raise RuntimeError(f"the {transport_name} client failed: {out['failed']}")
        counters = bridge.bridge.counters
    finally:
        if bridge is not None:
            bridge.stop()
        transport.close()
        reg.close()
    return _figures(transport_name, scene, seconds, rate, publish_rate, out, counters, before, after)


def _figures(transport, scene, seconds, rate, publish_rate, out, counters, before, after) -> dict:
    received = counters.received.get("/PSM1/servo_cp", 0)
    periods = after.periods - before.periods
    return {"transport": transport, "scene": scene, "seconds": seconds, "rate_hz": rate,
            "publish_rate_hz": publish_rate, "sent": out["sent"],
            "applied_pct": 100.0 * (received - counters.refused) / max(out["sent"], 1),
            "setpoint_back_pct": 100.0 * out["seen"] / max(out["sent"], 1),
            "to_setpoint_ms": _ms(out["to_setpoint_s"]), "to_measured_ms": _ms(out["to_measured_s"]),
            "rates_hz": out["rates_hz"],
            "control": {"periods": periods, "on_time_pct": 100.0 * (1 - (after.late_periods - before.late_periods)
                                                                     / max(periods, 1)),
                        "realtime_priority": after.realtime_priority}}
