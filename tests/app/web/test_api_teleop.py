"""A full headless teleoperation through the API on a non-realtime dVRK session.

Drive the left master so that the left tool's shaft is asked to go 10 mm past the
right tool's shaft, step, and read the state: the shaft-shaft constraint holds
(violation <= 0.001 mm) and the left master's force rose. Then change beta and see
the split change: with beta 0.99 the right tool yields (large tracking error), with
beta 0.01 it holds. ``teleop_flow`` takes any httpx-style client (a TestClient here, httpx against a
real server elsewhere).
"""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.service.registry import Registry
from app.web.app import create_app

SCENE = "dvrk_peg_transfer"
PAST_M = 0.010  # how far past the right shaft's axis the left shaft is asked to go
STEPS = 1500  # 1.5 s at dt = 1 ms: several tracking time constants (1 / eta = 20 ms)


def shaft(robot: dict, rcm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tool shaft a -> b (b at the tip side) from the state."""
    return np.asarray(robot["shaft"]["a"], float), np.asarray(robot["shaft"]["b"], float)


def constraint(state: dict, cid: str) -> dict:
    return next(c for c in state["constraints"] if c["id"] == cid)


def push_left_into_right_shaft(client, sid: str, headers: dict, rcms: list[np.ndarray]) -> tuple[dict, dict]:
    """Move the left master so the left shaft end goes PAST_M past the right shaft; step; (start, end) states."""
    start = client.get(f"/api/sessions/{sid}/state").json()
    left, right = start["robots"]
    master = next(m for m in start["masters"] if m["name"] == "left")
    _, b_left = shaft(left, rcms[0])
    a_right, b_right = shaft(right, rcms[1])
    # a point on the right shaft 10 mm up from its tool end, and the push direction toward it
    c = b_right + 0.010 * (a_right - b_right) / np.linalg.norm(a_right - b_right)
    u = (c - b_left) / np.linalg.norm(c - b_left)
    slave_move = c + PAST_M * u - b_left
    assert np.linalg.norm(slave_move) > constraint(start, "shaft_shaft")["distance"]  # really asks to cross
    # the master moves 1 / motion_scale times the slave distance (0.5 in this scene: twice as far)
    target = np.asarray(master["position"]) + slave_move / master["motion_scale"]
    r = client.put(f"/api/sessions/{sid}/masters/left/pose", headers=headers,
                   json={"position": target.tolist(), "wxyz": master["wxyz"]})
    assert r.status_code == 200, r.text
    r = client.post(f"/api/sessions/{sid}/step", headers=headers, json={"steps": STEPS})
    assert r.status_code == 200, r.text
    return start, r.json()


def teleop_flow(client) -> dict:
    """The whole flow; returns the measured numbers (for the report of a failure)."""
    scene = client.get(f"/api/scenes/{SCENE}").json()
    rcms = [np.asarray(r["base"]["position"], float) for r in scene["robots"]]
    r = client.post("/api/sessions", json={"scene": SCENE, "realtime": False})
    assert r.status_code == 201, r.text
    sid, headers = r.json()["id"], {"X-Operator-Token": r.json()["token"]}
    try:
        assert next(m for m in client.get(f"/api/sessions/{sid}/state").json()["masters"]
                    if m["name"] == "left")["motion_scale"] == 0.5
        start, end = push_left_into_right_shaft(client, sid, headers, rcms)
        ss = constraint(end, "shaft_shaft")
        assert ss["enabled"] and ss["violation_mm"] <= 0.001, ss
        assert ss["distance"] >= ss["safe_distance"] - 1e-6, ss
        f0 = next(m for m in start["masters"] if m["name"] == "left")["force_n"]
        f1 = next(m for m in end["masters"] if m["name"] == "left")["force_n"]
        assert f1 > f0 + 0.5, (f0, f1)  # newtons: the master feels the constraint
        assert end["solver"]["failed_solves"] == 0

        errors = {}
        for beta in (0.99, 0.01):
            assert client.post(f"/api/sessions/{sid}/reset", headers=headers).status_code == 200
            r = client.patch(f"/api/sessions/{sid}/params", headers=headers, json={"beta": beta})
            assert r.status_code == 200, r.text
            _, end_b = push_left_into_right_shaft(client, sid, headers, rcms)
            assert end_b["params"]["beta"] == beta
            assert constraint(end_b, "shaft_shaft")["violation_mm"] <= 0.001
            errors[beta] = {r["name"]: r["tracking_error_mm"] for r in end_b["robots"]}
        # beta weights the left tool's tracking: at 0.99 the right tool yields, at 0.01 it holds
        assert errors[0.99]["psm_right"] > errors[0.01]["psm_right"] + 5.0, errors
        assert errors[0.99]["psm_left"] < errors[0.01]["psm_left"], errors
        return {"force_n": (f0, f1), "shaft_shaft": ss, "tracking_error_mm": errors}
    finally:
        client.delete(f"/api/sessions/{sid}", headers=headers)


@pytest.fixture(scope="module")
def client():
    reg = Registry(console_factory=None)
    with TestClient(create_app(reg)) as c:
        yield c
    reg.close()


def test_pushing_the_left_tool_into_the_right_shaft_holds_the_constraint_and_raises_the_force(client):
    teleop_flow(client)


def test_a_stepped_session_is_deterministic_through_the_api(client):
    def run():
        body = client.post("/api/sessions", json={"realtime": False, "overrides": {"beta": 0.7}}).json()
        h = {"X-Operator-Token": body["token"]}
        client.put(f"/api/sessions/{body['id']}/masters/right/pose", headers=h,
                   json={"position": [0.13, -0.09, 0.05], "wxyz": [1, 0, 0, 0]})
        s = client.post(f"/api/sessions/{body['id']}/step", headers=h, json={"steps": 200}).json()
        client.delete(f"/api/sessions/{body['id']}", headers=h)
        return [r["q"] for r in s["robots"]]

    assert run() == run()
