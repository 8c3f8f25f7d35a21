"""Constraint geometry edited live: PATCH /api/sessions/{id}/constraints/{cid} with d_safe, a
plane's point and normal, a sphere's center and radius, a cuboid's center, half extents and
orientation; validated as the scene file is (422, nothing changes); through the thread and
the process loops; carried by share links; and the controller acts on the new geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.runtime import start_loop
from app.service.config import overrides_from_query, overrides_to_query
from app.service.registry import Registry
from app.sim import commands
from app.sim.scene import load_scene
from app.web.app import create_app
from tests.polling import wait_for

DVRK, INFANT = "dvrk_peg_transfer", "infant_peg_transfer"


@pytest.fixture(scope="module")
def registry():
    reg = Registry(console_factory=None, max_sessions=64)
    yield reg
    reg.close()


@pytest.fixture(scope="module")
def client(registry):
    with TestClient(create_app(registry), raise_server_exceptions=False) as c:
        yield c


def new_session(client, scene=DVRK, **extra):
    r = client.post("/api/sessions", json={"scene": scene, "realtime": False, **extra})
    assert r.status_code == 201, r.text
    return r.json()["id"], {"X-Operator-Token": r.json()["token"]}


def constraint(client, sid, cid):
    return next(c for c in client.get(f"/api/sessions/{sid}/state").json()["constraints"] if c["id"] == cid)


def patch(client, sid, h, cid, body):
    return client.patch(f"/api/sessions/{sid}/constraints/{cid}", headers=h, json=body)


def test_moving_a_plane_5_mm_into_the_tool_pushes_it_back_to_the_safe_distance_within_1_s(client):
    """The tool rests on the board plane at d_safe, pushed into it by its master; the plane
    moves 5 mm up, into the tool: 1 s of simulated time later the tool is at the new d_safe."""
    sid, h = new_session(client)
    s0 = client.get(f"/api/sessions/{sid}/state").json()
    start = next(m for m in s0["masters"] if m["name"] == "left")["position"]
    push = [start[0], start[1], start[2] - 0.12]  # motion scale 1/2: the tool's target is 60 mm lower
    assert client.put(f"/api/sessions/{sid}/masters/left/pose", headers=h,
                      json={"position": push, "wxyz": [1, 0, 0, 0]}).status_code == 200
    client.post(f"/api/sessions/{sid}/step", headers=h, json={"steps": 3000})
    c = constraint(client, sid, "left_tip_board")
    assert c["safe_distance"] == 0.001 and abs(c["distance"] - 0.001) < 1e-6  # resting on the plane
    tip_z = next(r for r in client.get(f"/api/sessions/{sid}/state").json()["robots"]
                 if r["name"] == "psm_left")["tip"]["position"][2]
    assert tip_z == pytest.approx(0.001, abs=1e-6)  # the board's top face is z = 0

    r = patch(client, sid, h, "left_tip_board", {"point": [0.0, 0.0, 0.005], "normal": [0.0, 0.0, 1.0]})
    assert r.status_code == 200, r.text
    assert r.json()["geometry"] == {"d_safe": 0.001, "point": [0.0, 0.0, 0.005], "normal": [0.0, 0.0, 1.0]}
    c = constraint(client, sid, "left_tip_board")
    assert c["distance"] == pytest.approx(-0.004, abs=1e-6) and c["violation"] == pytest.approx(0.005, abs=1e-6)
    state = client.post(f"/api/sessions/{sid}/step", headers=h, json={"steps": 1000}).json()  # 1 s at dt = 1 ms
    c = next(c for c in state["constraints"] if c["id"] == "left_tip_board")
    assert c["violation"] <= 1e-6 and abs(c["distance"] - 0.001) <= 1e-5, c
    tip = next(r for r in state["robots"] if r["name"] == "psm_left")["tip"]["position"]
    assert tip[2] == pytest.approx(0.006, abs=1e-5)
    other = next(c for c in state["constraints"] if c["id"] == "right_tip_board")
    assert other["geometry"]["point"][2] == pytest.approx(0.0)  # the other tool's plane did not move


def test_d_safe_of_a_shaft_shaft_constraint_changes_what_it_keeps(client):
    sid, h = new_session(client)
    r = patch(client, sid, h, "shaft_shaft", {"d_safe": 0.02})
    assert r.status_code == 200 and r.json()["geometry"] == {"d_safe": 0.02}
    assert constraint(client, sid, "shaft_shaft")["safe_distance"] == 0.02


def test_a_sphere_moves_and_grows(client):
    sid, h = new_session(client, INFANT)
    r = patch(client, sid, h, "left_entry_sphere", {"center": [-0.021, -0.03, 0.215], "radius": 0.003})
    assert r.status_code == 200, r.text
    c = constraint(client, sid, "left_entry_sphere")
    assert c["geometry"] == {"center": [-0.021, -0.03, 0.215], "radius": 0.003} and c["safe_distance"] == 0.003


def test_a_cuboid_moves_resizes_and_turns(client):
    sid, h = new_session(client, INFANT)
    q = [math.cos(0.1), 0.0, 0.0, math.sin(0.1)]
    r = patch(client, sid, h, "left_cuboid", {"center": [0.0, 0.0, 0.16], "half_extents": [0.04, 0.05, 0.02],
                                              "wxyz": q, "d_safe": 0.001})
    assert r.status_code == 200, r.text
    g = constraint(client, sid, "left_cuboid")["geometry"]
    assert g["center"] == [0.0, 0.0, 0.16] and g["half_extents"] == [0.04, 0.05, 0.02] and g["d_safe"] == 0.001
    np.testing.assert_allclose(g["wxyz"], q, atol=1e-12)
    # the distance is the tip's to the nearest of the new walls, in the turned box's frame
    t = np.array(next(r for r in client.get(f"/api/sessions/{sid}/state").json()["robots"]
                      if r["name"] == "arm_left")["tip"]["position"])
    c, s = math.cos(0.2), math.sin(0.2)  # rotation by 0.2 rad about z
    local = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ (t - [0.0, 0.0, 0.16])
    expected = float(np.min(np.array([0.04, 0.05, 0.02]) - np.abs(local)))
    assert constraint(client, sid, "left_cuboid")["distance"] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("cid, body, field", [
    ("left_tip_board", {"normal": [0.0, 0.0, 0.0]}, "normal"),
    ("left_tip_board", '{"point": [0.0, NaN, 0.0]}', "point"),
    ("left_tip_board", '{"d_safe": 1e999}', "d_safe"),
    ("left_tip_board", {"d_safe": -0.001}, "d_safe"),
    ("left_tip_board", {"radius": 0.01}, "radius"),
    ("left_tip_board", {"point": [0.0, 0.0]}, "point"),
    ("shaft_shaft", {"point": [0.0, 0.0, 0.0]}, "point"),
    ("left_joint_limits", {"d_safe": 0.01}, "d_safe"),
    ("left_tip_board", {"d_safe": 0.002, "normal": [0, 0, 0]}, "normal"),
])
def test_bad_geometry_is_a_422_and_changes_nothing(client, cid, body, field):
    sid, h = new_session(client)
    before = constraint(client, sid, cid)
    r = (client.patch(f"/api/sessions/{sid}/constraints/{cid}", headers={**h, "Content-Type": "application/json"},
                      content=body) if isinstance(body, str) else patch(client, sid, h, cid, body))
    assert r.status_code == 422, r.text
    if field is not None:
        assert r.json()["field"].split(".")[0] == field and r.json()["allowed"], r.json()
    assert constraint(client, sid, cid) == before


def test_bad_sphere_and_cuboid_values_are_422(client):
    sid, h = new_session(client, INFANT)
    for cid, body in (("left_entry_sphere", {"radius": 0.0}), ("left_entry_sphere", {"radius": 0.002, "d_safe": 0.003}),
                      ("left_cuboid", {"half_extents": [0.01, -0.01, 0.01]}), ("left_cuboid", {"wxyz": [1, 1, 0, 0]})):
        before = constraint(client, sid, cid)
        assert patch(client, sid, h, cid, body).status_code == 422, body
        assert constraint(client, sid, cid) == before


def test_changing_geometry_needs_the_token(client):
    sid, _ = new_session(client)
    assert patch(client, sid, {}, "shaft_shaft", {"d_safe": 0.02}).status_code == 403
    assert constraint(client, sid, "shaft_shaft")["safe_distance"] == 0.01


def test_share_link_and_demo_query_carry_the_edited_geometry(client, registry):
    sid, h = new_session(client)
    patch(client, sid, h, "left_tip_board", {"point": [0.0, 0.0, 0.004]})
    patch(client, sid, h, "shaft_shaft", {"d_safe": 0.015})
    share = client.post(f"/api/sessions/{sid}/share").json()
    geometry = share["configuration"]["overrides"]["geometry"]
    assert geometry == {"left_tip_board": {"point": [0.0, 0.0, 0.004]}, "shaft_shaft": {"d_safe": 0.015}}
    q = share["demo_url"].split("?", 1)[1]
    assert overrides_from_query([tuple(kv.split("=")) for kv in q.split("&")]) == share["configuration"]["overrides"]
    code = share["share_url"].rsplit("/", 1)[1]
    config = registry.link(code)
    live = registry.create(config["scene"], config["overrides"], realtime=False)
    try:
        snap = live.state()
        assert snap.constraint("left_tip_board").geometry["point"] == [0.0, 0.0, 0.004]
        assert snap.constraint("shaft_shaft").safe_distance == 0.015
        registry.reset(live)  # the configured start keeps the geometry
        assert live.state().constraint("left_tip_board").geometry["point"] == [0.0, 0.0, 0.004]
    finally:
        registry.delete(live.id)


def test_query_string_round_trip_of_geometry():
    o = {"geometry": {"floor": {"point": [0.0, 0.1, -0.2], "d_safe": 0.003}}}
    assert overrides_from_query([tuple(kv.split("=")) for kv in overrides_to_query(o).split("&")]) == o


@pytest.mark.parametrize("process", [False, True])
def test_geometry_edit_through_the_realtime_loops(process):
    """The command reaches the session in a control thread and in a control process."""
    scene = load_scene(DVRK)
    loop = start_loop(scene, realtime=True, process=process)
    try:
        loop.apply(commands.constraint_geometry(scene, "left_tip_board", {"point": [0.0, 0.0, 0.003]}))
        assert loop.snapshot().constraint("left_tip_board").geometry["point"] == [0.0, 0.0, 0.003]
        assert wait_for(lambda: loop.snapshot().constraint("left_tip_board").distance
                        == pytest.approx(loop.snapshot().robot("psm_left").tip.position[2] - 0.003, abs=1e-9),
                        timeout=10.0)
    finally:
        loop.stop()
