"""GET /api/capacity and the 503 of a realtime session past it (the registry's admission
with a fixed maximum: nothing here depends on this machine's speed)."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.service.admission import Admission
from app.service.registry import Registry
from app.web.app import create_app


def test_capacity_without_an_admission_rule_is_the_session_bound(client):
    cap = client.get("/api/capacity").json()
    assert cap["rule"] == "sessions" and cap["fits"] == cap["max_sessions"] == 8


def test_capacity_of_an_unknown_scene_is_a_404_naming_the_scenes(client):
    r = client.get("/api/capacity", params={"scene": "nope"})
    assert r.status_code == 404 and r.json()["field"] == "scene_id" and "dvrk_peg_transfer" in r.json()["allowed"]


def test_a_realtime_session_past_the_limit_is_a_503_and_a_stepped_one_a_201():
    reg = Registry(admission=Admission(max_realtime=1))
    try:
        with TestClient(create_app(reg), raise_server_exceptions=False) as c:
            assert c.post("/api/sessions", json={"realtime": True}).status_code == 201
            r = c.post("/api/sessions", json={"realtime": True})
            assert r.status_code == 503, r.text
            body = r.json()
            assert "1 realtime session runs" in body["error"] and "holds 1 on time" in body["error"]
            assert body["capacity"]["admits_stepped"] is True and body["allowed"] == [False]
            assert c.post("/api/sessions", json={"realtime": False}).status_code == 201
            assert len(reg.list()) == 2
    finally:
        reg.close()
