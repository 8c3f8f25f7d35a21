"""The API tests' app: one registry (no consoles) and a test client per module, a fresh
non-realtime session of the dVRK scene per test."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.service.registry import Registry
from app.web.app import create_app

SCENE = "dvrk_peg_transfer"


@pytest.fixture(scope="module")
def registry():
    reg = Registry(console_factory=None, max_sessions=8)
    yield reg
    reg.close()


@pytest.fixture(scope="module")
def client(registry):
    with TestClient(create_app(registry, sessions_per_minute=10_000), raise_server_exceptions=False) as c:
        yield c


@pytest.fixture
def session(client, registry):
    """A fresh non-realtime session: (id, headers with its operator token)."""
    r = client.post("/api/sessions", json={"scene": SCENE, "realtime": False})
    assert r.status_code == 201, r.text
    body = r.json()
    yield body["id"], {"X-Operator-Token": body["token"]}
    if registry.peek(body["id"]) is not None:
        registry.delete(body["id"])
