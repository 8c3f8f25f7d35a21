"""`vfi-teleop serve --host 0.0.0.0 --port P` as a user runs it (a real process, the control
loops in processes of their own): it listens on P and on nothing else that another machine can
reach; its links are on P; a drag through the console's socket moves the robot, through the
watch socket nothing; a control process killed with SIGKILL comes back; Ctrl-C stops it all.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import psutil
import pytest

from app.tools.bench_serve import ViserWsClient
from app.web.consoles import COOKIE
from tests.polling import wait_for

INPUT_KEYS = ("name", "position", "wxyz", "clutch", "motion_scale", "jaw_command", "locks", "registration", "poses")
"""A master's JSON state that only its operator changes (the force follows the settling robot)."""

ROOT = Path(__file__).resolve().parents[3]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("0.0.0.0", 0))
        return s.getsockname()[1]


def printed(proc, last: str, timeout: float = 120.0) -> tuple[dict[str, str], list[str]]:
    """What a started ``serve`` printed up to its ``last`` line, as {key: value} of its
    ``key: value`` lines, and its stderr lines (still collected after)."""
    lines: dict[str, str] = {}
    errors: list[str] = []
    threading.Thread(target=lambda: errors.extend(iter(proc.stderr.readline, "")), daemon=True).start()
    deadline = time.monotonic() + timeout
    while last not in lines and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        key, _, value = line.partition(":")
        lines[key.strip()] = value.strip()
    assert last in lines, (lines, errors)
    return lines, errors



@pytest.fixture(scope="module")
def served():
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--host", "0.0.0.0", "--port", str(port)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        lines, errors = printed(proc, "landing")
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as client:
            yield proc, port, lines, errors, client
    finally:
        children = psutil.Process(proc.pid).children(recursive=True) if proc.poll() is None else []
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:  # pragma: no cover - a hang is a failure
            proc.kill()
            raise
    assert proc.returncode == 0, errors
    gone, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, f"left running after Ctrl-C: {alive}"  # control processes and the fork server end too


def listening(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket the process and its descendants listen on."""
    out = []
    for p in [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]:
        try:
            conns = p.net_connections(kind="inet")
        except psutil.NoSuchProcess:
            continue
        out += [(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN]
    return out


def loopback(ip: str) -> bool:
    return ip.startswith("127.") or ip == "::1"


def test_serve_prints_links_on_its_port_a_warning_and_no_tokenless_operator_link(served):
    proc, port, lines, errors, client = served
    warnings = [e for e in errors if e.startswith("warning:")]
    assert len(warnings) == 1 and f"0.0.0.0:{port}" in warnings[0] and "grants control" in warnings[0]
    operator = lines["operator"].split()[0]
    assert operator == f"http://127.0.0.1:{port}/console/default/?token={operator.split('token=')[1]}"
    assert lines["watch"] == f"http://127.0.0.1:{port}/watch/default/"
    assert "console" not in lines  # the old tokenless console line
    assert all("token=" in v for v in lines.values() if "/console/" in v)
    body = client.post("/api/sessions", json={"realtime": True}).json()
    for url in (body["console_url"], body["watch_url"]):
        assert httpx.URL(url).port == port
    assert client.get(body["watch_url"]).status_code == 200  # its watch console starts now


def test_serve_listens_on_its_port_only_beyond_loopback(served):
    proc, port, lines, _, client = served
    client.get(lines["watch"])  # the start-up session's watch console too
    client.get(lines["operator"].split()[0])  # and its operator console (built when first opened)
    socks = listening(proc.pid)
    assert {p for ip, p in socks if not loopback(ip)} == {port}, socks
    assert len([s for s in socks if loopback(s[0])]) >= 3  # the consoles: operator and watch, on loopback


def test_a_drag_through_the_console_url_moves_the_robot_and_through_watch_nothing(served):
    _, _, lines, _, client = served
    console_url, watch_url = lines["operator"].split()[0], lines["watch"]
    r = client.get(console_url)
    assert r.status_code == 200
    gizmos: list[str] = []
    op = ViserWsClient(console_url, headers={"Cookie": f"{COOKIE}={r.cookies[COOKIE]}"},
                       on_message=lambda m: gizmos.append(m["name"]) if m["type"] == "TransformControlsMessage" else 0)
    watch = ViserWsClient(watch_url)
    try:
        assert wait_for(lambda: any(g.endswith("/masters/left") for g in gizmos), timeout=20.0)
        gizmo = next(g for g in gizmos if g.endswith("/masters/left"))
        state = client.get("/api/sessions/default/state").json()
        master = next(m for m in state["masters"] if m["name"] == "left")
        robot = next(r for r in state["robots"] if r["name"] == master["robot"])
        p0 = np.array(master["position"])
        # the watch socket: the same drag moves nothing
        watch.drag(gizmo, p0, phase="start")
        for k in range(1, 6):
            watch.drag(gizmo, p0 + [0.004 * k, 0.0, 0.0])
            time.sleep(0.05)
        time.sleep(0.5)
        inputs = lambda st: [{k: m[k] for k in INPUT_KEYS} for m in st["masters"]]  # noqa: E731 - not the force
        assert inputs(client.get("/api/sessions/default/state").json()) == inputs(state)
        op.drag(gizmo, p0, phase="start")
        for k in range(1, 11):
            op.drag(gizmo, p0 + [0.002 * k, 0.0, 0.0])
            time.sleep(0.05)
        op.drag(gizmo, p0 + [0.02, 0.0, 0.0], phase="end")

        def tip_x():
            s = client.get("/api/sessions/default/state").json()
            return next(r for r in s["robots"] if r["name"] == robot["name"])["tip"]["position"][0]

        assert wait_for(lambda: abs(tip_x() - robot["tip"]["position"][0] - 0.5 * 0.02) < 1e-3, timeout=5.0)
    finally:
        op.close()
        watch.close()


def test_a_killed_control_process_comes_back_and_takes_commands(served):
    proc, _, lines, _, client = served
    token = lines["operator"].split()[0].split("token=")[1]
    info = client.get("/api/sessions/default").json()
    pid = info["control"]["pid"]
    assert info["control"]["state"] == "running" and pid in [c.pid for c in psutil.Process(proc.pid).children(True)]
    os.kill(pid, signal.SIGKILL)
    killed = time.monotonic()
    def noticed():
        c = client.get("/api/sessions/default/state").json()["control"]
        return c["state"] != "running" or c["restarts"] >= 1

    assert wait_for(noticed, timeout=5.0, period=0.005)
    t_down = client.get("/api/sessions/default/state").json()["time"]  # the last state the server saw
    assert wait_for(lambda: client.get("/api/sessions/default/state").json()["time"] > t_down, timeout=10.0)
    back = time.monotonic() - killed
    s = client.get("/api/sessions/default").json()
    assert s["control"]["restarts"] >= 1 and s["control"]["state"] == "running", s["control"]
    assert s["control"]["pid"] != pid and "SIGKILL" in s["control"]["last_error"]
    assert back < 3.0, f"time advanced again {back:.2f} s after the kill"
    r = client.patch("/api/sessions/default/params", headers={"X-Operator-Token": token}, json={"beta": 0.7})
    assert r.status_code == 200 and r.json()["beta"] == 0.7


def test_sigterm_stops_serve_cleanly_with_its_control_processes_and_shared_memory():
    """As systemd or ``docker stop`` stop it: exit 0, every session closed (before, uvicorn's
    re-raised SIGTERM killed serve first: its period rings stayed in /dev/shm and Python warned
    of leaked shared memory)."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        assert wait_for(lambda: "landing" in (proc.stdout.readline() or "landing"), timeout=120.0)
        assert httpx.get(f"http://127.0.0.1:{port}/api/sessions/default/state", timeout=30.0).status_code == 200
        children = psutil.Process(proc.pid).children(recursive=True)
        ours = {os.path.basename(m.path) for m in psutil.Process(proc.pid).memory_maps()
                if m.path.startswith("/dev/shm/")}  # the session's period ring, as serve maps it
        assert ours
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "leaked" not in err and "Traceback" not in err, err
    gone, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, f"left running after SIGTERM: {alive}"
    assert not ours & set(os.listdir("/dev/shm"))  # gone: unlinked at the exit
