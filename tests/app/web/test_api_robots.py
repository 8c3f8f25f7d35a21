"""The CRTK routes of scripted robots (app/web/robots.py): servo and move commands, state
commands and the driver through the API, each refusal a 4xx JSON answer that changes nothing,
and a realtime session's move_cp busy until its goal."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tests.app.web.test_api import assert_error

ROBOT = "psm_left"


def robot(client, sid):
    r = client.get(f"/api/sessions/{sid}/robots/{ROBOT}")
    assert r.status_code == 200, r.text
    return r.json()


def step(client, sid, h, n):
    assert client.post(f"/api/sessions/{sid}/step", headers=h, json={"steps": n}).status_code == 200


def test_servo_cp_through_the_api_moves_the_tool_and_the_script_drives_it(client, session):
    sid, h = session
    r0 = robot(client, sid)
    assert r0["operating_state"] == "ENABLED" and r0["driver"] == "master" and r0["homed"]
    goal = np.array(r0["setpoint_cp"]["position"]) + [0.008, 0.0, -0.003]
    r = client.put(f"/api/sessions/{sid}/robots/{ROBOT}/servo_cp", headers=h,
                   json={"position": goal.tolist(), "wxyz": r0["setpoint_cp"]["wxyz"]})
    assert r.status_code == 200, r.text
    assert r.json()["driver"] == "commands" and r.json()["setpoint_cp"]["position"] == pytest.approx(goal.tolist())
    step(client, sid, h, 400)
    assert np.linalg.norm(np.array(robot(client, sid)["measured_cp"]["position"]) - goal) < 1e-5


def test_state_commands_and_refusals_through_the_api(client, session):
    sid, h = session
    r0 = robot(client, sid)
    assert client.post(f"/api/sessions/{sid}/robots/{ROBOT}/state_command", headers=h,
                       json={"command": "disable"}).json()["operating_state"] == "DISABLED"
    r = client.put(f"/api/sessions/{sid}/robots/{ROBOT}/move_jp", headers=h, json={"position": r0["measured_js"]})
    assert r.status_code == 422 and "DISABLED" in r.json()["error"]
    assert robot(client, sid)["busy"] is False
    r = client.post(f"/api/sessions/{sid}/robots/{ROBOT}/state_command", headers=h, json={"command": "fly"})
    assert r.status_code == 422
    r = client.put(f"/api/sessions/{sid}/robots/{ROBOT}/servo_cp", headers=h,
                   json={"position": [0.0, 0.0, 0.05], "wxyz": [1.0, 0.0, 0.0, 0.5]})
    assert_error(r, 422, "wxyz")
    r = client.put(f"/api/sessions/{sid}/robots/nope/servo_cp", headers=h,
                   json={"position": [0.0, 0.0, 0.05], "wxyz": [1.0, 0.0, 0.0, 0.0]})
    assert r.status_code == 404
    r = client.put(f"/api/sessions/{sid}/robots/{ROBOT}/driver", json={"driver": "master"})  # no token
    assert r.status_code in (401, 403)
    assert client.post(f"/api/sessions/{sid}/robots/{ROBOT}/state_command", headers=h,
                       json={"command": "enable"}).json()["operating_state"] == "ENABLED"


def test_a_realtime_move_cp_is_busy_until_its_goal(client):
    body = client.post("/api/sessions", json={"scene": "dvrk_peg_transfer", "realtime": True}).json()
    sid, h = body["id"], {"X-Operator-Token": body["token"]}
    try:
        r0 = robot(client, sid)
        goal = np.array(r0["setpoint_cp"]["position"]) + [0.01, 0.0, 0.0]
        r = client.put(f"/api/sessions/{sid}/robots/{ROBOT}/move_cp", headers=h,
                       json={"position": goal.tolist(), "wxyz": r0["setpoint_cp"]["wxyz"]})
        assert r.status_code == 200 and r.json()["busy"] is True
        deadline = time.monotonic() + 60.0
        while robot(client, sid)["busy"] and time.monotonic() < deadline:
            time.sleep(0.05)
        r1 = robot(client, sid)
        assert not r1["busy"] and r1["setpoint_cp"]["position"] == pytest.approx(goal.tolist(), abs=1e-12)
    finally:
        client.delete(f"/api/sessions/{sid}", headers=h)
