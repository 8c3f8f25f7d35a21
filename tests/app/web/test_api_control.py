"""The API over supervised control processes (Registry(control_process=True)), killed for
real: the session and its state say whether the loop runs; commands get 503 JSON with
Retry-After while it restarts and 503 with the reason once it has failed; reset starts it
again; stats are not stale; another session is not affected."""

from __future__ import annotations

import os
import signal

import pytest
from fastapi.testclient import TestClient

from app.service.registry import Registry
from app.web.app import create_app
from tests.polling import wait_for

from .test_api import assert_error


@pytest.fixture(scope="module")
def api():
    reg = Registry(console_factory=None, control_process=True)
    with TestClient(create_app(reg, sessions_per_minute=1000), raise_server_exceptions=False) as c:
        yield reg, c
    reg.close()


@pytest.fixture
def session(api):
    reg, c = api
    body = c.post("/api/sessions", json={"realtime": True}).json()
    yield body["id"], {"X-Operator-Token": body["token"]}
    if reg.peek(body["id"]) is not None:
        reg.delete(body["id"])


def control(c, sid) -> dict:
    return c.get(f"/api/sessions/{sid}").json()["control"]


def kill(c, sid) -> None:
    os.kill(control(c, sid)["pid"], signal.SIGKILL)


def test_session_and_state_carry_the_control_state(api, session):
    _, c = api
    sid, _ = session
    info = c.get(f"/api/sessions/{sid}").json()
    assert info["control"] == {"state": "running", "restarts": 0, "last_error": None, "pid": info["control"]["pid"]}
    assert c.get(f"/api/sessions/{sid}/state").json()["control"]["state"] == "running"
    assert wait_for(lambda: c.get(f"/api/sessions/{sid}").json()["stats"]["rate_hz"] > 100, timeout=5.0)


def test_after_a_kill_the_loop_restarts_and_a_patch_of_beta_succeeds(api, session):
    _, c = api
    sid, h = session
    kill(c, sid)
    assert wait_for(lambda: control(c, sid)["restarts"] >= 1 and control(c, sid)["state"] == "running", timeout=10.0)
    assert "SIGKILL" in control(c, sid)["last_error"]
    t = c.get(f"/api/sessions/{sid}/state").json()["time"]
    assert wait_for(lambda: c.get(f"/api/sessions/{sid}/state").json()["time"] > t, timeout=5.0)
    r = c.patch(f"/api/sessions/{sid}/params", headers=h, json={"beta": 0.9})
    assert r.status_code == 200 and r.json()["beta"] == 0.9


def test_three_deaths_fail_the_loop_commands_get_503_with_the_reason_and_reset_starts_it(api, session):
    reg, c = api
    sid, h = session
    other = c.post("/api/sessions", json={"realtime": True}).json()
    other_pid = control(c, other["id"])["pid"]
    for n in range(1, 3):
        kill(c, sid)
        assert wait_for(lambda n=n: control(c, sid)["restarts"] >= n and control(c, sid)["state"] == "running",
                        timeout=10.0)
    before = c.get(f"/api/sessions/{sid}/state").json()
    kill(c, sid)
    assert wait_for(lambda: control(c, sid)["state"] == "failed", timeout=5.0)
    info = c.get(f"/api/sessions/{sid}").json()
    assert info["stats"]["rate_hz"] == 0.0 and "3 times within 60 s" in info["control"]["last_error"]
    for method, path, payload in [("PATCH", "params", {"beta": 0.1}), ("PUT", "masters/left/clutch", {"engaged": True}),
                                  ("PUT", "masters/left/pose", {"position": [-0.1, -0.1, 0.06]}),
                                  ("PATCH", "constraints/shaft_shaft", {"enabled": False}), ("POST", "pause", None)]:
        r = c.request(method, f"/api/sessions/{sid}/{path}", headers=h, json=payload)
        body = assert_error(r, 503, "control")
        assert "failed" in body["error"] and "SIGKILL" in body["error"] and "reset" in body["allowed"]
        assert body["control"]["state"] == "failed" and "Retry-After" not in r.headers
    after = c.get(f"/api/sessions/{sid}/state").json()
    assert after["params"] == before["params"] and after["time"] >= before["time"]
    # the other session never noticed
    assert control(c, other["id"]) == {"state": "running", "restarts": 0, "last_error": None, "pid": other_pid}
    r = c.post(f"/api/sessions/{sid}/reset", headers=h)
    assert r.status_code == 200 and r.json()["control"]["state"] == "running" and r.json()["steps"] < 1000
    assert c.patch(f"/api/sessions/{sid}/params", headers=h, json={"beta": 0.1}).status_code == 200
    reg.delete(other["id"])


def test_a_command_to_a_hung_loop_is_applied_by_the_restarted_one_and_one_during_a_restart_is_a_503(api, session):
    _, c = api
    sid, h = session
    pid = control(c, sid)["pid"]
    os.kill(pid, signal.SIGSTOP)  # hung: it answers nothing until the supervisor kills it
    try:
        # the command is journaled: the restarted process applies it (no command lost), then it is answered
        r = c.patch(f"/api/sessions/{sid}/params", headers=h, json={"beta": 0.2})
        assert r.status_code == 200, r.text
        st = control(c, sid)
        assert st["state"] == "running" and st["restarts"] == 1 and "did not answer" in st["last_error"]
        assert c.get(f"/api/sessions/{sid}/state").json()["params"]["beta"] == 0.2
    finally:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    os.kill(control(c, sid)["pid"], signal.SIGKILL)
    assert wait_for(lambda: control(c, sid)["state"] != "running" or control(c, sid)["restarts"] == 2, timeout=10.0)
    r = c.patch(f"/api/sessions/{sid}/params", headers=h, json={"beta": 0.3})
    if r.status_code != 200:  # refused while restarting (a restart takes ~0.1 s: it may be done already)
        body = assert_error(r, 503, "control")
        assert body["control"]["state"] == "restarting" and r.headers["Retry-After"] == "1"
        assert body["allowed"] == "retry after 1 s"
    assert wait_for(lambda: control(c, sid)["state"] == "running", timeout=10.0)
    assert c.patch(f"/api/sessions/{sid}/params", headers=h, json={"beta": 0.3}).status_code == 200
