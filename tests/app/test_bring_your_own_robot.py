"""A user's own robot, end to end, from the README alone: the scene file is the README's
example, taken from the README ("Bring your own robot"), for a URDF (the xArm 7 of
example-robot-data, with its STL meshes) that no other test and no built-in scene uses.

`vfi-teleop check` passes and prints the summary; an API session on it steps; the tool tip
follows the master (under 1 mm after settling); the entry sphere and the floor plane hold
(violation <= 1 um) while the master pushes the tool against them. The console drawing its
meshes in chromium is in tests/browser/test_own_robot_browser.py.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.service.registry import Registry
from app.sim.scene import CATALOG
from app.tools.bench_meshes import readme_example
from app.web.app import create_app

ROOT = Path(__file__).resolve().parents[2]
STEPS = 1000  # 1 s at dt = 1 ms


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory) -> Path:
    pytest.importorskip("cmeel")  # example-robot-data is a cmeel package: the test extra installs it
    path = tmp_path_factory.mktemp("byo") / "my_scene.toml"
    path.write_text(readme_example(), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def client(scene_file):
    before = CATALOG.added
    sid = CATALOG.add_file(scene_file)
    assert sid == "my_arm"
    reg = Registry(console_factory=None, max_sessions=8)
    with TestClient(create_app(reg), raise_server_exceptions=False) as c:
        yield c
    reg.close()
    CATALOG.use(*before)


def test_check_passes_and_prints_the_summary(scene_file):
    r = subprocess.run([sys.executable, "-m", "app", "check", str(scene_file)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout
    assert "robot 'arm': 7 DOF, joints joint1, joint2, joint3, joint4, joint5, joint6, joint7" in out
    assert re.search(r"tip \[0\.4096, 0\.0, 0\.0813\] m, "
                     r"shaft \[0\.4096, 0\.0, 0\.3313\] -> \[0\.4096, 0\.0, 0\.0813\] m", out), out
    assert "constraint 'trocar' (entry-sphere, safe zone): distance 0.0 mm, safe distance 3.0 mm" in out
    assert "constraint 'floor' (tip-plane, restricted zone): distance 81.3 mm, safe distance 5.0 mm" in out
    assert "warning" not in out and out.strip().endswith(f"{scene_file}: ok")


def _session(client):
    r = client.post("/api/sessions", json={"scene": "my_arm", "realtime": False})
    assert r.status_code == 201, r.text
    return r.json()["id"], {"X-Operator-Token": r.json()["token"]}


def _drive(client, sid, h, position, wxyz=(1.0, 0.0, 0.0, 0.0), steps=STEPS):
    assert client.put(f"/api/sessions/{sid}/masters/hand/pose", headers=h,
                      json={"position": list(position), "wxyz": list(wxyz)}).status_code == 200
    r = client.post(f"/api/sessions/{sid}/step", headers=h, json={"steps": steps})
    assert r.status_code == 200, r.text
    return r.json()


def test_the_scene_is_listed_and_an_api_session_steps(client):
    listed = {s["id"]: s for s in client.get("/api/scenes").json()}
    assert listed["my_arm"]["available"] and listed["my_arm"]["robots"][0]["urdf"] == "xarm7.urdf"
    sid, h = _session(client)
    state = client.post(f"/api/sessions/{sid}/step", headers=h, json={"steps": 100}).json()
    assert state["steps"] == 100 and len(state["robots"][0]["q"]) == 7 and state["solver"]["failed_solves"] == 0


def test_the_tool_tip_follows_the_master(client):
    sid, h = _session(client)
    start = [0.4, -0.3, 0.2]
    s0 = client.get(f"/api/sessions/{sid}/state").json()
    tip0 = s0["robots"][0]["tip"]["position"]
    for move in ([0.02, 0.0, 0.0], [0.02, 0.03, -0.02], [-0.03, 0.01, 0.03]):
        state = _drive(client, sid, h, [a + b for a, b in zip(start, move)], steps=2000)
        robot = state["robots"][0]
        assert robot["tracking_error_m"] < 1e-3, robot
        expected = [t + 0.5 * m for t, m in zip(tip0, move)]  # motion scale 1/2, identity registration
        assert max(abs(a - b) for a, b in zip(robot["tip"]["position"], expected)) < 1e-3
        assert all(c["violation"] <= 1e-6 for c in state["constraints"]), state["constraints"]


def test_the_entry_sphere_and_the_floor_hold_while_the_master_pushes_against_them(client):
    sid, h = _session(client)
    start = [0.4, -0.3, 0.2]
    worst = {"trocar": 0.0, "floor": 0.0}
    reached = {"trocar": 0.0, "floor": 1.0}

    def watch(state):
        for c in state["constraints"]:
            if c["id"] in worst:
                worst[c["id"]] = max(worst[c["id"]], c["violation"])
        d = {c["id"]: c["distance"] for c in state["constraints"]}
        reached["trocar"] = max(reached["trocar"], d["trocar"])
        reached["floor"] = min(reached["floor"], d["floor"])

    # tilt the handle while moving sideways: the tool's shaft is pushed out of the trocar
    for k in range(1, 9):
        a = 0.05 * k
        wxyz = (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0)
        watch(_drive(client, sid, h, [start[0] + 0.01 * k, start[1], start[2]], wxyz, steps=250))
    # and down, far below the floor
    for k in range(1, 9):
        watch(_drive(client, sid, h, [start[0] + 0.08, start[1], start[2] - 0.05 * k], steps=250))
    assert reached["trocar"] > 0.0029, reached  # the shaft was pushed to the sphere's boundary (3 mm) ...
    assert reached["floor"] < 0.0051, reached  # ... and the tip to the floor's safe distance (5 mm)
    assert worst["trocar"] <= 1e-6 and worst["floor"] <= 1e-6, worst
