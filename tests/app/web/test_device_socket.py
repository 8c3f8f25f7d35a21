"""The device stream (/api/sessions/{id}/masters/{name}/device) on a real server: the token,
the protocol (hello, samples in, a reply per control period with the echoed t), bad messages
answered on the socket without changing anything, abuse closing it, the reply rate, a deleted
session; and the issue's must-hold: with beta = 0.01 and the left tool pushed into the right
shaft, the force the socket returns exceeds 0.5 N and grows while pushed (control loop in a
process of its own, as `serve` runs it)."""

from __future__ import annotations

import json
import time

import httpx
import numpy as np
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app.device import DeviceClient, DeviceError
from app.service.registry import Registry
from app.web.app import running
from tests.polling import wait_for

SCENE = "dvrk_peg_transfer"
L0 = [-0.14, -0.10, 0.06]


@pytest.fixture(scope="module")
def server():
    reg = Registry(console_factory=None, control_process=True)
    try:
        with running(reg, "127.0.0.1", 0, sessions_per_minute=10_000) as srv:
            yield f"http://127.0.0.1:{srv.port}", reg
    finally:
        reg.close()


@pytest.fixture
def new_session(server):
    """Make sessions on the server (non-realtime unless asked): (id, token); deleted after the test."""
    base, reg = server
    made = []

    def make(realtime: bool = False, **overrides) -> tuple[str, str]:
        body = httpx.post(f"{base}/api/sessions", json={"scene": SCENE, "realtime": realtime,
                                                        "overrides": overrides}, timeout=120).json()
        made.append(body["id"])
        return body["id"], body["token"]

    yield make
    for sid in made:
        if reg.peek(sid) is not None:
            reg.delete(sid)


def step(base, sid, token, n=1) -> dict:
    r = httpx.post(f"{base}/api/sessions/{sid}/step", headers={"X-Operator-Token": token}, json={"steps": n})
    assert r.status_code == 200, r.text
    return r.json()


def ws_url(base, sid, name="left", query=""):
    return base.replace("http://", "ws://") + f"/api/sessions/{sid}/masters/{name}/device" + query


def refused(url, **kw) -> tuple[int, dict]:
    with pytest.raises(InvalidStatus) as exc:
        connect(url, proxy=None, **kw)
    return exc.value.response.status_code, json.loads(exc.value.response.body)


def test_the_handshake_needs_the_token_a_known_session_and_master(server, new_session):
    base, _ = server
    sid, token = new_session()
    status, body = refused(ws_url(base, sid))
    assert status == 403 and body["field"] == "token" and "operator token" in body["error"]
    assert refused(ws_url(base, sid, query="?token=wrong"))[0] == 403
    assert refused(ws_url(base, "nope", query=f"?token={token}"))[0] == 404
    status, body = refused(ws_url(base, sid, "middle", query=f"?token={token}"))
    assert status == 404 and body["allowed"] == ["left", "right"]
    status, body = refused(ws_url(base, sid, query=f"?token={token}&rate=5000"))
    assert status == 422 and body["field"] == "rate"
    with connect(ws_url(base, sid), proxy=None, additional_headers={"X-Operator-Token": token}) as ws:
        assert json.loads(ws.recv(5))["type"] == "hello"  # the header works as well


def test_hello_then_a_reply_per_control_period_with_the_echoed_stamp(server, new_session):
    base, _ = server
    sid, token = new_session()
    with DeviceClient(base, sid, "left", token) as dev:
        h = dev.hello
        assert (h["master"], h["robot"], h["dt"], h["position"], h["state"]) == ("left", "psm_left", 0.001, L0,
                                                                                 "following")
        assert h["jaw"] == {"min": -0.698, "max": 1.396}
        dev.send([L0[0] + 0.01, L0[1], L0[2]], [1, 0, 0, 0], jaw=0.5, t=123.25)
        assert wait_for(lambda: httpx.get(f"{base}/api/sessions/{sid}/state").json()["masters"][0]["poses"] == 1)
        n = dev.periods
        s = step(base, sid, token, 20)
        assert wait_for(lambda: dev.periods >= n + 20)
        p = dev.latest
        assert p.t == 123.25 and p.steps == 20 and p.state == "following" and p.poses == 1
        robot = s["robots"][0]
        assert np.allclose(p.tip_position, robot["tip"]["position"], atol=1e-15)
        assert np.allclose(p.force, s["masters"][0]["force"], atol=1e-15) and p.force_n > 0.1
        assert 0.0 < p.jaw < 0.5 and p.active == ()


@pytest.mark.parametrize("message, field", [
    ("not json", "message"),
    ('[1, 2, 3]', "message"),
    ('{"position": [0, 0, 0], "wxyz": [1, 0, 0, 0]}', "message"),  # no t
    ('{"position": [0, 0, 0], "wxyz": [1, 0, 0, 0], "t": 1, "speed": 3}', "message"),
    ('{"position": [0, 0], "wxyz": [1, 0, 0, 0], "t": 1}', "position"),
    ('{"position": [NaN, 0, 0], "wxyz": [1, 0, 0, 0], "t": 1}', "position"),
    ('{"position": [9, 0, 0], "wxyz": [1, 0, 0, 0], "t": 1}', "position"),  # outside the workspace bound
    ('{"position": [0, 0, 0], "wxyz": [0, 0, 0, 0], "t": 1}', "wxyz"),
    ('{"position": [0, 0, 0], "wxyz": [1, 0, 0, 0], "t": "now"}', "t"),
    ('{"position": [0, 0, 0], "wxyz": [1, 0, 0, 0], "t": 1, "jaw": 2.0}', "jaw"),
    ('{"position": [0, 0, 0], "wxyz": [1, 0, 0, 0], "t": 1, "clutch": "yes"}', "clutch"),
])
def test_a_bad_message_gets_an_error_the_socket_stays_open_and_nothing_changes(server, new_session, message, field):
    base, _ = server
    sid, token = new_session()
    before = httpx.get(f"{base}/api/sessions/{sid}/state").json()["masters"]
    with DeviceClient(base, sid, "left", token) as dev:
        dev.send_raw(message)
        assert wait_for(lambda: len(dev.errors) == 1)
        err = dev.errors[0]
        assert err["type"] == "error" and err["field"] == field and err["error"] and err["allowed"]
        assert httpx.get(f"{base}/api/sessions/{sid}/state").json()["masters"] == before
        dev.send([L0[0], L0[1] + 0.01, L0[2]], [1, 0, 0, 0], t=7.0)  # the socket still works
        assert wait_for(lambda: httpx.get(f"{base}/api/sessions/{sid}/state").json()["masters"][0]["poses"] == 1)
        assert dev.closed is None


def test_repeated_abuse_closes_the_socket_with_a_reason(server, new_session):
    base, _ = server
    sid, token = new_session()
    with DeviceClient(base, sid, "left", token) as dev:
        for _ in range(25):
            try:
                dev.send_raw('{"position": "here"}')
            except DeviceError:
                break
        assert wait_for(lambda: dev.closed is not None)
        code, reason = dev.closed
        assert code == 1008 and "more than 20 bad messages" in reason and "position" in reason


def test_replies_come_at_the_requested_rate(server, new_session):
    base, _ = server
    sid, token = new_session()
    steps: list[int] = []
    with DeviceClient(base, sid, "left", token, rate=100.0, on_period=lambda p: steps.append(p.steps)) as dev:
        assert dev.hello["rate"] == 100.0
        step(base, sid, token, 1000)  # 1 s of control periods
        assert wait_for(lambda: len(steps) >= 100)
        time.sleep(0.2)
    assert len(steps) == 100 and set(np.diff(steps)) == {10}  # one reply per 10 ms of simulated time


def test_deleting_the_session_closes_the_socket_with_a_reason(server, new_session):
    base, _ = server
    sid, token = new_session()
    with DeviceClient(base, sid, "left", token) as dev:
        httpx.delete(f"{base}/api/sessions/{sid}", headers={"X-Operator-Token": token})
        assert wait_for(lambda: dev.closed is not None)
        assert dev.closed == (1008, "the session was deleted")


def _push_direction(state: dict) -> tuple[np.ndarray, float]:
    """Unit vector from the left shaft's tool end toward a point on the right shaft 10 mm up from
    its tool end, and that distance (m, slave side)."""
    (left, right) = state["robots"]
    b_left = np.array(left["shaft"]["b"])
    a_r, b_r = np.array(right["shaft"]["a"]), np.array(right["shaft"]["b"])
    c = b_r + 0.010 * (a_r - b_r) / np.linalg.norm(a_r - b_r)
    return (c - b_left) / np.linalg.norm(c - b_left), float(np.linalg.norm(c - b_left))


def test_with_beta_001_the_force_pushing_into_the_right_shaft_exceeds_half_a_newton_and_grows(server, new_session):
    base, _ = server
    sid, token = new_session(realtime=True, beta=0.01)
    u, reach = _push_direction(httpx.get(f"{base}/api/sessions/{sid}/state").json())
    forces: list[tuple[float, float, bool]] = []  # (simulated time, |force|, shaft-shaft active)
    with DeviceClient(base, sid, "left", token,
                      on_period=lambda p: forces.append((p.time, p.force_n, "shaft_shaft" in p.active))) as dev:
        p0, r0, scale = np.array(dev.hello["position"]), dev.hello["wxyz"], 0.5
        push = reach + 0.030  # slave side: 30 mm past the right shaft
        t0, rate, seconds = time.perf_counter(), 500.0, 3.0
        k = 0
        while (now := time.perf_counter() - t0) < seconds + 0.5:  # push for 3 s, then hold
            dev.send(p0 + u * push * min(1.0, now / seconds) / scale, r0)
            k += 1
            time.sleep(max(0.0, t0 + k / rate - time.perf_counter()))
        time.sleep(0.1)
    f = np.array(forces)
    contact = f[f[:, 2] > 0.5]
    assert len(contact) > 100, "the left shaft never met the right one"
    t_contact, t_end = contact[0, 0], f[-1, 0] - 0.5  # the push ends 0.5 s before the last reply
    windows = np.linspace(t_contact, t_end, 5)
    means = [f[(f[:, 0] >= a) & (f[:, 0] < b), 1].mean() for a, b in zip(windows, windows[1:])]
    assert all(b > a for a, b in zip(means, means[1:])), means  # grows while pushed
    assert f[-1, 1] > 0.5 and max(means) > 0.5, (f[-1, 1], means)
