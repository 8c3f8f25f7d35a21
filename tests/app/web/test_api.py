"""Every endpoint of the HTTP API through TestClient, and every bad input:
a 4xx whose JSON body names the field and what is allowed; never a 500, never a
half-applied change, never NaN in a response. No consoles here (no console factory).
"""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
from fastapi.testclient import TestClient

from app.service.registry import Registry
from app.sim.commands import MAX_STEPS_PER_CALL
from app.web.app import create_app

SCENE = "dvrk_peg_transfer"


def assert_error(r, status: int, field: str | None = None):
    """A 4xx with the error body; the field named when given; strict JSON."""
    assert r.status_code == status, (r.status_code, r.text)
    body = json.loads(r.text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c} in {r.text}"))
    assert isinstance(body["error"], str) and body["error"]
    assert "Traceback" not in r.text
    if field is not None:
        assert body["field"] is not None and body["field"].split(".")[0] == field, body
        assert body["allowed"], body
    return body


def state(client, sid):
    r = client.get(f"/api/sessions/{sid}/state")
    assert r.status_code == 200
    return r.json()


# ------------------------------------------------------------------ scenes
def test_scenes_lists_id_title_description_robots_and_constraints(client):
    r = client.get("/api/scenes")
    assert r.status_code == 200
    scenes = {s["id"]: s for s in r.json()}
    assert SCENE in scenes
    s = scenes[SCENE]
    assert s["title"] and s["description"]
    assert [x["name"] for x in s["robots"]] == ["psm_left", "psm_right"]
    assert "shaft_shaft" in [c["id"] for c in s["constraints"]]
    assert client.get(f"/api/scenes/{SCENE}").json()["id"] == SCENE


def test_scene_picture_is_an_svg_drawing(client):
    r = client.get(f"/api/scenes/{SCENE}/picture.svg")
    assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")
    assert r.text.startswith("<svg") and "<line" in r.text


def test_unknown_scene_is_a_404_listing_the_scenes(client):
    body = assert_error(client.get("/api/scenes/nope"), 404, "scene_id")
    assert SCENE in body["allowed"]
    assert_error(client.get("/api/scenes/nope/picture.svg"), 404, "scene_id")


# ------------------------------------------------------------------ sessions
def test_create_returns_id_token_and_links_and_the_listing_hides_the_token(client, session):
    sid, headers = session
    token = headers["X-Operator-Token"]
    assert len(token) >= 20
    listing = client.get("/api/sessions")
    assert listing.status_code == 200
    assert sid in [s["id"] for s in listing.json()]
    one = client.get(f"/api/sessions/{sid}")
    assert one.status_code == 200 and one.json()["realtime"] is False
    assert token not in listing.text and token not in one.text
    assert one.json()["watch_url"].endswith(f"/watch/{sid}/")
    assert "/d/" in one.json()["share_url"]


def test_create_response_has_console_watch_and_share_urls(client, registry):
    r = client.post("/api/sessions", json={"realtime": False, "overrides": {"beta": 0.2}})
    body = r.json()
    assert r.status_code == 201
    assert body["console_url"] == f"http://testserver/console/{body['id']}/?token={body['token']}"
    assert body["watch_url"] == f"http://testserver/watch/{body['id']}/"
    assert "/d/" in body["share_url"]
    assert state(client, body["id"])["params"]["beta"] == 0.2
    registry.delete(body["id"])


def test_state_has_robots_masters_forces_constraints_solver_and_time(client, session):
    sid, _ = session
    s = state(client, sid)
    assert {"robots", "masters", "constraints", "solver", "time", "params"} <= set(s)
    assert all("force_n" in m for m in s["masters"])
    c = next(c for c in s["constraints"] if c["id"] == "shaft_shaft")
    assert {"distance", "safe_distance", "violation"} <= set(c)
    assert {"status", "solve_time"} <= set(s["solver"])


def test_delete_removes_the_session(client, registry):
    body = client.post("/api/sessions", json={"realtime": False}).json()
    headers = {"X-Operator-Token": body["token"]}
    assert_error(client.delete(f"/api/sessions/{body['id']}"), 403, "token")
    r = client.delete(f"/api/sessions/{body['id']}", headers=headers)
    assert r.status_code == 200 and r.json() == {"deleted": body["id"]}
    assert_error(client.get(f"/api/sessions/{body['id']}"), 404, "id")
    assert registry.peek(body["id"]) is None


def test_delete_of_a_realtime_session_stops_its_thread(client, registry):
    body = client.post("/api/sessions", json={"realtime": True}).json()
    rt = registry.peek(body["id"]).loop
    assert rt._thread is not None and rt._thread.is_alive()
    thread = rt._thread
    client.delete(f"/api/sessions/{body['id']}", headers={"Authorization": f"Bearer {body['token']}"})
    assert not thread.is_alive()


# ------------------------------------------------------------------ masters
def test_pose_is_set_and_a_non_unit_quaternion_is_normalised(client, session):
    sid, h = session
    r = client.put(f"/api/sessions/{sid}/masters/left/pose", headers=h,
                   json={"position": [-0.13, -0.1, 0.06], "wxyz": [2.0, 0.0, 0.0, 0.0]})
    assert r.status_code == 200, r.text
    assert r.json()["wxyz"] == [1.0, 0.0, 0.0, 0.0]
    m = state(client, sid)["masters"][0]
    assert m["position"] == [-0.13, -0.1, 0.06] and m["wxyz"] == [1.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("body, field", [
    ({"position": [0, 0, 0], "wxyz": [0, 0, 0, 0]}, "wxyz"),  # zero quaternion
    ({"position": [0, 0, 0], "wxyz": [1, 0, 0]}, "wxyz"),  # wrong length
    ({"position": [0, 0], "wxyz": [1, 0, 0, 0]}, "position"),
    ({"position": [0, 0, 0, 0], "wxyz": [1, 0, 0, 0]}, "position"),
    ({"position": "here", "wxyz": [1, 0, 0, 0]}, "position"),  # wrong type
    ({"position": [0, "a", 0], "wxyz": [1, 0, 0, 0]}, "position"),
    ({"position": [0, True, 0], "wxyz": [1, 0, 0, 0]}, "position"),
    ({"wxyz": [1, 0, 0, 0]}, "position"),  # missing
    ({"position": [0, 0, 0], "wxyz": [1, 0, 0, 0], "extra": 1}, "extra"),
])
def test_bad_pose_is_rejected_and_changes_nothing(client, session, body, field):
    sid, h = session
    before = state(client, sid)["masters"]
    assert_error(client.put(f"/api/sessions/{sid}/masters/left/pose", headers=h, json=body), 422, field)
    assert state(client, sid)["masters"] == before


@pytest.mark.parametrize("text, field", [
    ('{"position": [NaN, 0, 0], "wxyz": [1, 0, 0, 0]}', "position"),
    ('{"position": [0, Infinity, 0], "wxyz": [1, 0, 0, 0]}', "position"),
    ('{"position": [0, 0, 0], "wxyz": [-Infinity, 0, 0, 0]}', "wxyz"),
    ('{"position": [0, 0, 0], "wxyz": [NaN, NaN, NaN, NaN]}', "wxyz"),  # non-finite quaternion
    ('{"position": [1e400, 0, 0], "wxyz": [1, 0, 0, 0]}', "position"),  # overflows to infinity
    ('{"position": [0, 0, 0], ', "body"),  # not JSON
])
def test_non_finite_or_malformed_pose_is_a_4xx(client, session, text, field):
    sid, h = session
    r = client.put(f"/api/sessions/{sid}/masters/left/pose", content=text,
                   headers={**h, "Content-Type": "application/json"})
    assert_error(r, 422, field)


def test_unknown_master_is_a_404_listing_the_masters(client, session):
    sid, h = session
    body = assert_error(client.put(f"/api/sessions/{sid}/masters/nobody/pose", headers=h,
                                   json={"position": [0, 0, 0], "wxyz": [1, 0, 0, 0]}), 404, "name")
    assert body["allowed"] == ["left", "right"]
    assert_error(client.put(f"/api/sessions/{sid}/masters/nobody/clutch", headers=h, json={"engaged": True}),
                 404, "name")


def test_clutch_press_and_release(client, session):
    sid, h = session
    r = client.put(f"/api/sessions/{sid}/masters/right/clutch", headers=h, json={"engaged": True})
    assert r.status_code == 200 and r.json() == {"name": "right", "engaged": True}
    assert state(client, sid)["masters"][1]["clutch"] is True
    client.put(f"/api/sessions/{sid}/masters/right/clutch", headers=h, json={"engaged": False})
    assert state(client, sid)["masters"][1]["clutch"] is False


@pytest.mark.parametrize("body", [{"engaged": "yes"}, {"engaged": 1}, {"engaged": None}, {}])
def test_bad_clutch_is_a_422_naming_engaged(client, session, body):
    sid, h = session
    assert_error(client.put(f"/api/sessions/{sid}/masters/left/clutch", headers=h, json=body), 422, "engaged")


# ------------------------------------------------------------------ params
def test_patch_params_any_subset(client, session):
    sid, h = session
    r = client.patch(f"/api/sessions/{sid}/params", headers=h,
                     json={"beta": 0.99, "alpha": 0.9, "eta": 40.0, "eta_d": 5.0, "motion_scale": 0.25})
    assert r.status_code == 200, r.text
    p = state(client, sid)["params"]
    assert (p["beta"], p["alpha"], p["eta"], p["eta_d"]) == (0.99, 0.9, 40.0, 5.0)
    assert {m["motion_scale"] for m in state(client, sid)["masters"]} == {0.25}
    r = client.patch(f"/api/sessions/{sid}/params", headers=h, json={"beta": 0.01})
    assert r.status_code == 200 and state(client, sid)["params"]["beta"] == 0.01


def test_patch_solver(client, session):
    from controller.solvers import available_solvers

    sid, h = session
    other = [s for s in available_solvers() if s != state(client, sid)["solver"]["name"]][0]
    assert client.patch(f"/api/sessions/{sid}/params", headers=h, json={"solver": other}).status_code == 200
    assert state(client, sid)["solver"]["name"] == other
    body = assert_error(client.patch(f"/api/sessions/{sid}/params", headers=h, json={"solver": "magic"}),
                        422, "solver")
    assert other in body["allowed"]


@pytest.mark.parametrize("body, field", [
    ({"beta": 1.5}, "beta"), ({"beta": -0.1}, "beta"), ({"alpha": 2}, "alpha"),
    ({"eta": 0}, "eta"), ({"eta": -5}, "eta"), ({"eta": 1e9}, "eta"),
    ({"eta_d": 1000.0}, "eta_d"),  # eta_d * dt must be < 1
    ({"motion_scale": 0}, "motion_scale"), ({"motion_scale": 100}, "motion_scale"),
    ({"beta": "high"}, "beta"), ({"beta": True}, "beta"), ({"beta": [0.5]}, "beta"),
    ({"gamma": 1.0}, "gamma"), ({}, "params"),
    ({"beta": 0.2, "eta": -1}, "eta"),  # one bad value: nothing applied
])
def test_bad_params_are_rejected_all_or_nothing(client, session, body, field):
    sid, h = session
    before = state(client, sid)["params"]
    b = assert_error(client.patch(f"/api/sessions/{sid}/params", headers=h, json=body), 422, field)
    assert b["allowed"]
    assert state(client, sid)["params"] == before


@pytest.mark.parametrize("text", ['{"beta": NaN}', '{"eta": Infinity}', '{"alpha": -Infinity}'])
def test_non_finite_params_are_rejected(client, session, text):
    sid, h = session
    before = state(client, sid)["params"]
    r = client.patch(f"/api/sessions/{sid}/params", content=text, headers={**h, "Content-Type": "application/json"})
    assert_error(r, 422)
    assert state(client, sid)["params"] == before


# ------------------------------------------------------------------ constraints
def test_toggle_constraint(client, session):
    sid, h = session
    r = client.patch(f"/api/sessions/{sid}/constraints/shaft_shaft", headers=h, json={"enabled": False})
    assert r.status_code == 200 and r.json() == {"id": "shaft_shaft", "enabled": False, "geometry": {"d_safe": 0.01}}
    c = next(c for c in state(client, sid)["constraints"] if c["id"] == "shaft_shaft")
    assert c["enabled"] is False


def test_unknown_constraint_is_a_404_listing_the_constraints(client, session):
    sid, h = session
    body = assert_error(client.patch(f"/api/sessions/{sid}/constraints/nope", headers=h, json={"enabled": False}),
                        404, "cid")
    assert "shaft_shaft" in body["allowed"]


@pytest.mark.parametrize("body", [{"enabled": "off"}, {"enabled": 0}, {}])
def test_bad_constraint_toggle_is_a_422(client, session, body):
    sid, h = session
    assert_error(client.patch(f"/api/sessions/{sid}/constraints/shaft_shaft", headers=h, json=body), 422, "enabled")


# ------------------------------------------------------------------ step and reset
def test_step_returns_the_new_state_and_reset_goes_back(client, session):
    sid, h = session
    r = client.post(f"/api/sessions/{sid}/step", headers=h, json={"steps": 20})
    assert r.status_code == 200 and r.json()["steps"] == 20
    assert math.isclose(r.json()["time"], 0.02)
    client.patch(f"/api/sessions/{sid}/params", headers=h, json={"beta": 0.9})
    r = client.post(f"/api/sessions/{sid}/reset", headers=h)
    assert r.status_code == 200 and r.json()["steps"] == 0 and r.json()["params"]["beta"] == 0.5


def test_reset_keeps_the_sessions_configured_overrides(client, registry):
    body = client.post("/api/sessions", json={"realtime": False, "overrides": {
        "beta": 0.99, "constraints": {"shaft_shaft": False}}}).json()
    h = {"X-Operator-Token": body["token"]}
    client.patch(f"/api/sessions/{body['id']}/params", headers=h, json={"beta": 0.3})
    s = client.post(f"/api/sessions/{body['id']}/reset", headers=h).json()
    assert s["params"]["beta"] == 0.99
    assert next(c for c in s["constraints"] if c["id"] == "shaft_shaft")["enabled"] is False
    registry.delete(body["id"])


@pytest.mark.parametrize("body", [{"steps": 0}, {"steps": -3}, {"steps": MAX_STEPS_PER_CALL + 1},
                                  {"steps": 1.5}, {"steps": "10"}, {"steps": True}])
def test_bad_step_counts_are_a_422_naming_steps(client, session, body):
    sid, h = session
    b = assert_error(client.post(f"/api/sessions/{sid}/step", headers=h, json=body), 422, "steps")
    assert str(MAX_STEPS_PER_CALL) in b["allowed"]
    assert state(client, sid)["steps"] == 0


def test_stepping_a_realtime_session_is_a_409(client, registry):
    body = client.post("/api/sessions", json={"realtime": True}).json()
    r = client.post(f"/api/sessions/{body['id']}/step", headers={"X-Operator-Token": body["token"]},
                    json={"steps": 1})
    assert_error(r, 409, "realtime")
    registry.delete(body["id"])


def test_pause_and_resume_a_realtime_session(client, registry):
    body = client.post("/api/sessions", json={"realtime": True}).json()
    h = {"X-Operator-Token": body["token"]}
    assert client.post(f"/api/sessions/{body['id']}/pause", headers=h).json()["paused"] is True
    assert client.post(f"/api/sessions/{body['id']}/resume", headers=h).json()["paused"] is False
    registry.delete(body["id"])


def test_pause_of_a_stepped_session_is_a_409(client, session):
    sid, h = session
    assert_error(client.post(f"/api/sessions/{sid}/pause", headers=h), 409, "realtime")


# ------------------------------------------------------------------ unknown ids, tokens
@pytest.mark.parametrize("method, path, body", [
    ("GET", "/api/sessions/nope", None),
    ("GET", "/api/sessions/nope/state", None),
    ("DELETE", "/api/sessions/nope", None),
    ("PUT", "/api/sessions/nope/masters/left/pose", {"position": [0, 0, 0], "wxyz": [1, 0, 0, 0]}),
    ("PUT", "/api/sessions/nope/masters/left/clutch", {"engaged": True}),
    ("PATCH", "/api/sessions/nope/params", {"beta": 0.5}),
    ("PATCH", "/api/sessions/nope/constraints/shaft_shaft", {"enabled": True}),
    ("POST", "/api/sessions/nope/step", {"steps": 1}),
    ("POST", "/api/sessions/nope/reset", None),
    ("GET", "/api/sessions/nope/stream", None),
])
def test_unknown_session_is_a_404_on_every_route(client, method, path, body):
    assert_error(client.request(method, path, json=body), 404, "id")


@pytest.mark.parametrize("method, path, body", [
    ("PUT", "masters/left/pose", {"position": [0, 0, 0], "wxyz": [1, 0, 0, 0]}),
    ("PUT", "masters/left/clutch", {"engaged": True}),
    ("PATCH", "params", {"beta": 0.9}),
    ("PATCH", "constraints/shaft_shaft", {"enabled": False}),
    ("POST", "step", {"steps": 1}),
    ("POST", "reset", None),
    ("DELETE", "", None),
])
@pytest.mark.parametrize("token", [None, "wrong-token", ""])
def test_mutations_without_the_operator_token_are_a_403_and_change_nothing(client, session, method, path, body,
                                                                          token):
    sid, _ = session
    before = state(client, sid)
    headers = {} if token is None else {"X-Operator-Token": token}
    r = client.request(method, f"/api/sessions/{sid}/{path}".rstrip("/"), json=body, headers=headers)
    assert_error(r, 403, "token")
    assert state(client, sid) == before


def test_token_in_query_or_bearer_header_is_accepted(client, session):
    sid, h = session
    token = h["X-Operator-Token"]
    assert client.post(f"/api/sessions/{sid}/step?token={token}", json={"steps": 1}).status_code == 200
    assert client.post(f"/api/sessions/{sid}/step", json={"steps": 1},
                       headers={"Authorization": f"Bearer {token}"}).status_code == 200


# ------------------------------------------------------------------ create: bad input, limit
@pytest.mark.parametrize("body, field", [
    ({"scene": "nope"}, "scene"),
    ({"scene": 3}, "scene"),
    ({"realtime": "no"}, "realtime"),
    ({"overrides": {"beta": 7}}, "beta"),
    ({"overrides": {"beta": "x"}}, "overrides"),
    ({"overrides": {"constraints": {"nope": False}}}, "constraints"),
    ({"overrides": {"constraints": {"shaft_shaft": "off"}}}, "overrides"),
    ({"overrides": {"masters": {"nobody": {"position": [0, 0, 0]}}}}, "masters"),
    ({"overrides": {"masters": {"left": {"position": [0, 0, 0], "wxyz": [0, 0, 0, 0]}}}}, "masters"),
    ({"overrides": {"zeta": 1}}, "overrides"),
    ({"colour": "red"}, "colour"),
])
def test_bad_create_is_a_422_and_registers_nothing(client, registry, body, field):
    before = len(registry.list())
    assert_error(client.post("/api/sessions", json=body), 422, field)
    assert len(registry.list()) == before and registry._pending == 0


def test_session_limit_is_a_429_with_a_clear_message():
    reg = Registry(console_factory=None, max_sessions=2)
    with TestClient(create_app(reg)) as c:
        for _ in range(2):
            assert c.post("/api/sessions", json={"realtime": False}).status_code == 201
        r = c.post("/api/sessions", json={"realtime": False})
        body = assert_error(r, 429)
        assert "limit is 2" in body["error"]
        first = reg.list()[0]
        c.delete(f"/api/sessions/{first.id}", headers={"X-Operator-Token": first.token})
        assert c.post("/api/sessions", json={"realtime": False}).status_code == 201
    reg.close()


def test_past_the_limit_an_idle_session_is_evicted():
    reg = Registry(console_factory=None, max_sessions=1, evict_idle_after=0.0)
    with TestClient(create_app(reg)) as c:
        a = c.post("/api/sessions", json={"realtime": False}).json()
        b = c.post("/api/sessions", json={"realtime": False})
        assert b.status_code == 201
        assert [s.id for s in reg.list()] == [b.json()["id"]] and reg.peek(a["id"]) is None
    reg.close()


# ------------------------------------------------------------------ stream, JSON, docs
def test_stream_sends_snapshots_as_server_sent_events(client, session):
    sid, _ = session
    with client.stream("GET", f"/api/sessions/{sid}/stream?rate=60&count=3") as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        events = [json.loads(line[5:]) for line in r.iter_lines() if line.startswith("data:")]
    assert len(events) == 3 and all(e["scene"] == SCENE for e in events)


def test_stream_can_be_closed_by_the_client(client, registry, session):
    sid, _ = session
    with client.stream("GET", f"/api/sessions/{sid}/stream?rate=60") as r:
        lines = r.iter_lines()
        got = [next(lines) for _ in range(6)]
    assert sum(x.startswith("data:") for x in got) >= 1


@pytest.mark.parametrize("query", ["rate=0", "rate=1000", "rate=-1", "rate=fast", "rate=nan", "rate=inf",
                                   "count=0"])
def test_stream_rate_is_bounded(client, session, query):
    sid, _ = session
    field = query.split("=")[0]
    assert_error(client.get(f"/api/sessions/{sid}/stream?{query}"), 422, field)


def test_non_finite_values_in_a_state_become_null(client, session, registry):
    sid, _ = session
    live = registry.peek(sid)
    live.loop.session.t = float("nan")  # as if a computation had produced NaN
    r = client.get(f"/api/sessions/{sid}/state")
    assert r.status_code == 200 and r.json()["time"] is None
    json.loads(r.text, parse_constant=lambda c: pytest.fail(c))
    live.loop.session.t = 0.0


def test_docs_and_openapi_are_served(client):
    page = client.get("/docs")
    assert page.status_code == 200
    # Swagger UI comes from this server, not from a CDN (no internet here)
    assert "cdn" not in page.text.lower() and "/docs-assets/swagger-ui-bundle.js" in page.text
    js = client.get("/docs-assets/swagger-ui-bundle.js")
    assert js.status_code == 200 and len(js.content) > 100_000
    assert client.get("/docs-assets/swagger-ui.css").status_code == 200
    assert client.get("/openapi.json").json()["openapi"].startswith("3.0")  # what that Swagger UI renders
    spec = client.get("/openapi.json").json()
    for p in ("/api/scenes", "/api/sessions", "/api/sessions/{id}/state", "/api/sessions/{id}/masters/{name}/pose",
              "/api/sessions/{id}/params", "/api/sessions/{id}/step", "/api/sessions/{id}/stream"):
        assert p in spec["paths"]


def test_unknown_page_is_a_json_404(client):
    assert_error(client.get("/api/nothing-here"), 404)


# ------------------------------------------------------------------ bounds, sizes, budgets
@pytest.mark.parametrize("position", [[1e308, -1e308, 0.0], [0.0, 2.5, 0.0], [-1.5, -1.5, 0.0]])
def test_a_master_position_outside_the_workspace_bound_is_a_422_naming_it(client, session, position):
    sid, h = session
    before = state(client, sid)
    body = assert_error(client.put(f"/api/sessions/{sid}/masters/left/pose", headers=h,
                                   json={"position": position, "wxyz": [1, 0, 0, 0]}), 422, "position")
    assert "workspace bound of 2 m" in body["error"] and "world.workspace_radius" in body["error"]
    assert "within 2 m of the world origin" in body["allowed"]
    assert state(client, sid) == before


def test_a_body_over_1_mib_is_a_413_and_changes_nothing(client, session, registry):
    sid, h = session
    before, n = state(client, sid), len(registry.list())
    big = '{"beta": 0.3, "pad": "' + "x" * (1024 * 1024) + '"}'
    r = client.patch(f"/api/sessions/{sid}/params", content=big, headers={**h, "Content-Type": "application/json"})
    body = assert_error(r, 413)
    assert body["field"] == "body" and "(1 MiB)" in body["allowed"]
    chunked = client.post("/api/sessions", content=iter([b'{"scene": "', b"x" * (1024 * 1024), b'"}']),
                          headers={"Content-Type": "application/json"})  # no Content-Length: counted as it comes
    assert_error(chunked, 413)
    assert state(client, sid) == before and len(registry.list()) == n
    ok = client.patch(f"/api/sessions/{sid}/params", content='{"beta": 0.3}',
                      headers={**h, "Content-Type": "application/json"})
    assert ok.status_code == 200


def test_new_sessions_past_the_clients_budget_are_a_429_and_demo_links_count_too():
    reg = Registry(console_factory=None, max_sessions=8)
    with TestClient(create_app(reg, sessions_per_minute=3)) as c:
        assert c.post("/api/sessions", json={"realtime": False}).status_code == 201
        assert c.get(f"/demo/{SCENE}", follow_redirects=False).status_code == 303
        assert c.post("/api/sessions", json={"realtime": False}).status_code == 201
        n = len(reg.list())
        for r in (c.post("/api/sessions", json={"realtime": False}), c.get(f"/demo/{SCENE}", follow_redirects=False)):
            body = assert_error(r, 429, "sessions")
            assert "limit is 3 a minute" in body["error"] and "try again in" in body["allowed"]
            assert 1 <= int(r.headers["Retry-After"]) <= 60
        assert len(reg.list()) == n
        # another client address has its own budget
        other = TestClient(create_app(reg, sessions_per_minute=3), client=("10.0.0.2", 5000))
        assert other.post("/api/sessions", json={"realtime": False}).status_code == 201
    reg.close()


def test_the_scene_list_is_built_once_per_scene_file_version(client, monkeypatch):
    from app.sim.scene import scene_entries
    from app.web import deps

    loads = []
    real = deps.load_scene
    monkeypatch.setattr(deps, "load_scene", lambda sid: loads.append(sid) or real(sid))
    deps._scene_infos.clear()
    first = client.get("/api/scenes").json()
    n = len(loads)
    assert n >= 1 and client.get("/api/scenes").json() == first and len(loads) == n  # nothing parsed again
    entry = next(e for e in scene_entries() if e.available)
    changed = dataclasses.replace(entry, title="edited")  # what the catalog makes of a changed file
    assert deps.entry_info(changed) is not deps.entry_info(entry) and len(loads) == n + 2
