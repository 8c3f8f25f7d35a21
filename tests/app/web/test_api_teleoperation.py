"""The dVRK-style teleoperation routes: jaw, operator presence, locks, alignment and
registration, each with its semantics through the API and each bad input a 4xx JSON answer
that names the field and changes nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.dq import rotation_matrix
from tests.app.web.test_api import assert_error, state

SCENE = "dvrk_peg_transfer"
L0 = [-0.14, -0.10, 0.06]


def master(snap: dict, name: str = "left") -> dict:
    return next(m for m in snap["masters"] if m["name"] == name)


def desired(snap: dict, robot: str = "psm_left") -> np.ndarray:
    return np.array(next(r for r in snap["robots"] if r["name"] == robot)["desired"]["position"])


def step(client, sid, h, n):
    r = client.post(f"/api/sessions/{sid}/step", headers=h, json={"steps": n})
    assert r.status_code == 200, r.text
    return r.json()


def put(client, sid, h, path, body):
    return client.put(f"/api/sessions/{sid}/{path}", headers=h, json=body)


def test_the_state_reports_the_teleoperation_fields(client, session):
    sid, _ = session
    s = state(client, sid)
    assert s["operator_present"] is True and s["camera"]["fov"] == 1.0
    m = master(s)
    assert m["state"] == "following" and m["jaw_command"] == 0.0 and m["jaw"] == 0.0
    assert m["alignment"]["mode"] == "offset" and m["alignment"]["tolerance"] == pytest.approx(math.radians(5))
    assert m["locks"] == {"translation": False, "rotation": False} and m["registration"]["frame"] == "world"


# ------------------------------------------------------------------ jaw
def test_a_jaw_command_moves_the_jaw_at_the_jaw_rate(client, session):
    sid, h = session
    r = put(client, sid, h, "masters/left/jaw", {"angle": 1.2})
    assert r.status_code == 200 and r.json() == {"name": "left", "jaw_command": 1.2, "jaw": 0.0}
    s = step(client, sid, h, 100)
    assert master(s)["jaw"] == pytest.approx(100 * 0.001 * 2 * math.pi, rel=1e-9) and master(s)["jaw_command"] == 1.2
    assert master(step(client, sid, h, 200))["jaw"] == 1.2


@pytest.mark.parametrize("body, field", [({"angle": 1.5}, "angle"), ({"angle": -1.0}, "angle"),
                                         ({"angle": "0.5"}, "angle"), ({}, "angle"), ({"angle": 0.1, "x": 1}, "x"),
                                         ({"angle": None}, "angle")])
def test_a_bad_jaw_angle_is_a_422_naming_angle(client, session, body, field):
    sid, h = session
    before = master(state(client, sid))
    body_json = assert_error(put(client, sid, h, "masters/left/jaw", body), 422, field)
    if body.get("angle") == 1.5:
        assert "[-0.698, 1.396]" in body_json["allowed"]
    assert master(state(client, sid)) == before


@pytest.mark.parametrize("raw", ['{"angle": NaN}', '{"angle": Infinity}', '{"angle": -Infinity}'])
def test_a_non_finite_jaw_angle_is_a_422(client, session, raw):
    sid, h = session
    r = client.put(f"/api/sessions/{sid}/masters/left/jaw", headers={**h, "Content-Type": "application/json"},
                   content=raw)
    assert_error(r, 422, "angle")


def test_jaw_needs_the_token_and_a_known_master(client, session):
    sid, h = session
    assert_error(client.put(f"/api/sessions/{sid}/masters/left/jaw", json={"angle": 0.1}), 403, "token")
    assert_error(put(client, sid, h, "masters/nobody/jaw", {"angle": 0.1}), 404, "name")


# ------------------------------------------------------------------ operator presence
def test_without_the_operator_the_robots_hold_and_with_it_they_follow(client, session):
    sid, h = session
    r = put(client, sid, h, "operator", {"present": False})
    assert r.status_code == 200 and r.json() == {"present": False, "masters": {"left": "disabled", "right": "disabled"}}
    t0 = desired(state(client, sid))
    assert put(client, sid, h, "masters/left/pose", {"position": [L0[0] + 0.02, L0[1], L0[2]]}).status_code == 200
    s = step(client, sid, h, 100)
    assert np.array_equal(desired(s), t0) and master(s)["force_n"] == 0.0
    assert put(client, sid, h, "operator", {"present": True}).json()["masters"]["left"] == "following"
    s = step(client, sid, h, 1)
    np.testing.assert_allclose(desired(s), t0, atol=1e-15)  # engaging where the hand is: no jump
    put(client, sid, h, "masters/left/pose", {"position": [L0[0] + 0.04, L0[1], L0[2]]})
    np.testing.assert_allclose(desired(step(client, sid, h, 1)) - t0, [0.01, 0, 0], atol=1e-15)


@pytest.mark.parametrize("body", [{"present": "yes"}, {"present": 1}, {}, {"present": True, "when": 3}])
def test_a_bad_presence_is_a_422(client, session, body):
    sid, h = session
    assert_error(put(client, sid, h, "operator", body), 422, "when" if "when" in body else "present")
    assert state(client, sid)["operator_present"] is True


# ------------------------------------------------------------------ locks
def test_a_locked_translation_holds_its_value_until_unlocked(client, session):
    sid, h = session
    put(client, sid, h, "masters/left/pose", {"position": [L0[0] + 0.01, L0[1], L0[2]]})
    t_lock = desired(step(client, sid, h, 5))
    r = put(client, sid, h, "masters/left/lock", {"translation": True})
    assert r.json() == {"name": "left", "translation": True, "rotation": False, "state": "following"}
    put(client, sid, h, "masters/left/pose", {"position": [L0[0] + 0.05, L0[1] + 0.02, L0[2]]})
    assert np.array_equal(desired(step(client, sid, h, 5)), t_lock)
    assert put(client, sid, h, "masters/left/lock", {"translation": False}).json()["translation"] is False
    np.testing.assert_allclose(desired(step(client, sid, h, 1)), t_lock, atol=1e-15)


@pytest.mark.parametrize("body, field", [({}, "lock"), ({"translation": "on"}, "translation"),
                                         ({"rotation": 0}, "rotation")])
def test_a_bad_lock_is_a_422(client, session, body, field):
    sid, h = session
    assert_error(put(client, sid, h, "masters/left/lock", body), 422, field)
    assert master(state(client, sid))["locks"] == {"translation": False, "rotation": False}


# ------------------------------------------------------------------ alignment
def test_absolute_alignment_waits_for_the_master_to_match_the_tool(client, session):
    sid, h = session
    r = put(client, sid, h, "masters/left/alignment", {"mode": "absolute", "tolerance": 0.05})
    assert r.status_code == 200 and r.json()["mode"] == "absolute" and r.json()["state"] == "following"
    put(client, sid, h, "masters/left/clutch", {"engaged": True})
    put(client, sid, h, "masters/left/clutch", {"engaged": False})
    s = state(client, sid)
    assert master(s)["state"] == "aligning" and master(s)["alignment"]["error"] > 0.05
    t0 = desired(s)
    put(client, sid, h, "masters/left/pose", {"position": [L0[0] + 0.02, L0[1], L0[2]]})
    assert np.array_equal(desired(step(client, sid, h, 20)), t0)
    aligned = master(state(client, sid))["alignment"]["aligned_wxyz"]  # what the console's align button does
    put(client, sid, h, "masters/left/pose", {"position": [L0[0] + 0.02, L0[1], L0[2]], "wxyz": aligned})
    s = step(client, sid, h, 1)
    assert master(s)["state"] == "following" and master(s)["alignment"]["error"] < 1e-6
    np.testing.assert_allclose(desired(s), t0, atol=1e-15)


@pytest.mark.parametrize("body, field", [({"mode": "tilted"}, "mode"), ({"tolerance": 0.0}, "tolerance"),
                                         ({"tolerance": 3.5}, "tolerance"), ({"tolerance": "5"}, "tolerance"),
                                         ({}, "alignment")])
def test_a_bad_alignment_is_a_422(client, session, body, field):
    sid, h = session
    assert_error(put(client, sid, h, "masters/left/alignment", body), 422, field)
    assert master(state(client, sid))["alignment"]["mode"] == "offset"


# ------------------------------------------------------------------ registration
def test_camera_registration_moves_the_tool_along_the_camera_axes(client, session):
    sid, h = session
    r = put(client, sid, h, "masters/left/registration", {"frame": "camera"})
    cam = state(client, sid)["camera"]
    assert r.json()["frame"] == "camera" and np.allclose(r.json()["wxyz"], cam["wxyz"], atol=1e-15)
    t0 = desired(step(client, sid, h, 1))  # the change alone does not move the tool
    put(client, sid, h, "masters/left/pose", {"position": [L0[0] + 0.01, L0[1], L0[2]]})
    t1 = desired(step(client, sid, h, 1))
    R = rotation_matrix(np.array(cam["wxyz"]))
    np.testing.assert_allclose(R.T @ (t1 - t0), [0.005, 0, 0], atol=1e-15)  # +x in the image
    put(client, sid, h, "masters/left/pose", {"position": [L0[0] + 0.01, L0[1] + 0.01, L0[2]]})
    t2 = desired(step(client, sid, h, 1))
    np.testing.assert_allclose(R.T @ (t2 - t1), [0, 0.005, 0], atol=1e-15)  # +y: down in the image


@pytest.mark.parametrize("body, field", [({"frame": "moon"}, "frame"), ({}, "frame"), ({"frame": 1}, "frame")])
def test_a_bad_registration_is_a_422(client, session, body, field):
    sid, h = session
    assert_error(put(client, sid, h, "masters/left/registration", body), 422, field)
    assert master(state(client, sid))["registration"]["frame"] == "world"


def test_the_new_routes_need_the_token(client, session):
    sid, _ = session
    for path, body in [("operator", {"present": False}), ("masters/left/lock", {"rotation": True}),
                       ("masters/left/alignment", {"mode": "absolute"}),
                       ("masters/left/registration", {"frame": "camera"})]:
        assert_error(client.put(f"/api/sessions/{sid}/{path}", json=body), 403, "token")
    s = state(client, sid)
    assert s["operator_present"] and master(s)["state"] == "following"
