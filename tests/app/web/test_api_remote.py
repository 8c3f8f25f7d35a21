"""A session's remote arms and masters through the real FastAPI app: ``remote`` of GET
/api/sessions/{id} read from real ``ArmGate``s fed with samples, and POST .../remote/{name}/state
(the operator's Enable and Home): token, unknown arm, command, no remote robots, a failing link."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.bridge.remote.gate import STALE_AFTER
from tests.app.web.remote_links import dvrk_links


class Clock:
    """A monotonic clock the test moves (s)."""

    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def remote(session, registry):
    """The session with its two PSMs remote (/PSM1, /PSM2) and the left master (/MTML): (id, headers, links, clock)."""
    sid, headers = session
    live = registry.peek(sid)
    clock = Clock()
    live.remote = dvrk_links(live.loop.rig, {"psm_left": "/PSM1", "psm_right": "/PSM2"}, {"left": "/MTML"}, clock=clock)
    return sid, headers, live.remote, clock


def remote_of(client, sid: str) -> dict:
    r = client.get(f"/api/sessions/{sid}")
    assert r.status_code == 200, r.text
    return {s["name"]: s for s in r.json()["remote"]}


def feed(links, clock, arm: str, q, n: int = 5, period: float = 0.01) -> None:
    """n measured_js samples of q, 10 ms apart in stamps and in receive time."""
    for k in range(n):
        clock.t += period
        assert links.measure(arm, q, stamp=1000.0 + clock.t) is None


def test_a_session_without_remote_robots_says_null_and_refuses_state_commands_with_409(client, session):
    sid, headers = session
    assert client.get(f"/api/sessions/{sid}").json()["remote"] is None
    assert all(s["remote"] is None for s in client.get("/api/sessions").json() if s["id"] == sid)
    r = client.post(f"/api/sessions/{sid}/remote/psm_left/state", json={"command": "enable"}, headers=headers)
    assert r.status_code == 409, r.text
    assert "no remote robots" in r.json()["error"] and r.json()["field"] == "remote"


def test_the_remote_field_is_each_gate_s_state_as_it_changes(client, remote, registry):
    sid, headers, links, clock = remote
    q = np.array(registry.peek(sid).loop.rig.robots[0].q_home)  # psm_left
    s = remote_of(client, sid)
    assert list(s) == ["psm_left", "psm_right", "left"]  # arms first, in the scene's order
    left = s["psm_left"]
    assert (left["kind"], left["transport"], left["namespace"]) == ("arm", "ros1", "/PSM1")
    assert left["operating_state"] is None and left["homed"] is None and left["age_s"] is None
    assert left["rate_hz"] == 0.0 and left["setpoint"] is None and left["force_saturated"] is None
    assert left["holding"].startswith("not engaged yet")

    links.state("psm_left", "DISABLED", False)
    feed(links, clock, "psm_left", q)
    clock.t += 0.02
    left = remote_of(client, sid)["psm_left"]
    assert (left["operating_state"], left["homed"]) == ("DISABLED", False)
    assert left["rate_hz"] == pytest.approx(100.0, rel=1e-6)  # stamps 10 ms apart
    assert left["age_s"] == pytest.approx(0.02, abs=1e-9)
    assert links.engage("psm_left") == "the arm is DISABLED (commands only while ENABLED)"

    links.state("psm_left", "ENABLED", True)
    feed(links, clock, "psm_left", q, n=1)
    assert links.engage("psm_left") is None
    assert links.send("psm_left", q + 1e-3)
    left = remote_of(client, sid)["psm_left"]
    assert left["holding"] is None and (left["operating_state"], left["homed"]) == ("ENABLED", True)
    assert left["setpoint"] == pytest.approx(list(q + 1e-3), abs=0)

    clock.t += STALE_AFTER + 0.001  # no measured_js for longer than the bound: held, and it stays held
    left = remote_of(client, sid)["psm_left"]
    assert left["holding"].startswith("measured_js stale: 51.0 ms old"), left["holding"]
    feed(links, clock, "psm_left", q, n=1)
    assert remote_of(client, sid)["psm_left"]["holding"] == left["holding"]  # fresh samples resume nothing


def test_a_bad_measurement_and_a_fault_are_named_in_holding(client, remote, registry):
    sid, _, links, clock = remote
    q = np.array(registry.peek(sid).loop.rig.robots[1].q_home)  # psm_right
    links.state("psm_right", "ENABLED", True)
    feed(links, clock, "psm_right", q)
    assert links.engage("psm_right") is None
    bad = list(q)
    bad[2] = math.nan
    clock.t += 0.01
    assert links.measure("psm_right", bad, stamp=1000.0 + clock.t) is not None
    held = remote_of(client, sid)["psm_right"]["holding"]
    assert held.startswith("/PSM2/measured_js: a position is not finite"), held
    # the other arm's gate is its own: still waiting for the operator
    assert remote_of(client, sid)["psm_left"]["holding"].startswith("not engaged yet")

    feed(links, clock, "psm_right", q)
    assert links.engage("psm_right") is None
    links.state("psm_right", "FAULT", True)
    assert remote_of(client, sid)["psm_right"]["holding"] == "the arm is FAULT (commands only while ENABLED)"


def test_a_master_s_status_comes_from_its_watch_and_force_limiter(client, remote):
    sid, _, links, clock = remote
    m = remote_of(client, sid)["left"]
    assert (m["kind"], m["namespace"], m["operating_state"], m["homed"]) == ("master", "/MTML", None, None)
    assert m["holding"] == "operator_present released" and m["force_saturated"] is False
    for k in range(4):
        clock.t += 0.002
        links.master_sample("left", stamp=clock.t)
    links.force("left", [0.0, 0.0, -46.0])  # eq. (7) asks 46 N of an MTM bounded at 3 N
    m = remote_of(client, sid)["left"]
    assert m["holding"] is None and m["force_saturated"] is True
    assert m["rate_hz"] == pytest.approx(500.0, rel=1e-6) and m["age_s"] == pytest.approx(0.0, abs=1e-12)


def test_enable_and_home_reach_request_state_once_each_with_the_operator_token_only(client, remote):
    sid, headers, links, _ = remote
    url = f"/api/sessions/{sid}/remote/psm_left/state"
    for bad in ({}, {"X-Operator-Token": "wrong"}):
        r = client.post(url, json={"command": "enable"}, headers=bad)
        assert r.status_code == 403 and "operator token" in r.json()["error"], r.text
    assert links.requests == []
    r = client.post(url, json={"command": "enable"}, headers=headers)
    assert r.status_code == 200, r.text
    assert r.json()["name"] == "psm_left" and r.json()["command"] == "enable"
    assert r.json()["status"]["namespace"] == "/PSM1"
    assert client.post(f"/api/sessions/{sid}/remote/psm_right/state", json={"command": "home"},
                       headers=headers).status_code == 200
    assert links.requests == [("psm_left", "enable"), ("psm_right", "home")]


def test_an_unknown_arm_is_404_and_a_command_not_allowed_422_naming_what_is(client, remote):
    sid, headers, links, _ = remote
    r = client.post(f"/api/sessions/{sid}/remote/psm3/state", json={"command": "enable"}, headers=headers)
    assert r.status_code == 404 and r.json()["allowed"] == ["psm_left", "psm_right"], r.text
    r = client.post(f"/api/sessions/{sid}/remote/left/state", json={"command": "enable"}, headers=headers)
    assert r.status_code == 404 and "a master takes no state command" in r.json()["error"], r.text
    for command in ("disable", "unhome", "ENABLE"):
        r = client.post(f"/api/sessions/{sid}/remote/psm_left/state", json={"command": command}, headers=headers)
        assert r.status_code == 422 and r.json()["allowed"] == ["enable", "home"], r.text
        assert repr(command) in r.json()["error"]
    r = client.post(f"/api/sessions/{sid}/remote/psm_left/state", json={"command": "enable", "x": 1}, headers=headers)
    assert r.status_code == 422 and r.json()["allowed"] == ["command"], r.text
    assert links.requests == []


def test_a_link_that_fails_is_a_clear_json_error_never_a_500(client, remote):
    sid, headers, links, _ = remote

    def refuse(name, command):
        raise ValueError(f"{name} is not connected")

    def broken(name, command):
        raise RuntimeError("rospy: publisher closed")

    links.request_state = refuse
    r = client.post(f"/api/sessions/{sid}/remote/psm_left/state", json={"command": "home"}, headers=headers)
    assert r.status_code == 422 and "psm_left is not connected" in r.json()["error"], r.text
    links.request_state = broken
    r = client.post(f"/api/sessions/{sid}/remote/psm_left/state", json={"command": "home"}, headers=headers)
    assert r.status_code == 502 and "RuntimeError: rospy: publisher closed" in r.json()["error"], r.text
    links.statuses = lambda: 1 / 0
    r = client.get(f"/api/sessions/{sid}")
    assert r.status_code == 502 and "ZeroDivisionError" in r.json()["error"] and "Traceback" not in r.text
