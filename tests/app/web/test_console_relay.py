"""The consoles through the API's one port: /console/{id}/ (operator) and /watch/{id}/
(read-only), page and websocket relayed to each session's viser server on loopback.

Websocket clients speak viser's protocol like a browser tab (tests/app/console/test_console_ws.py)
and connect where the viser page would: the page's URL without its query and trailing slash.
"""

from __future__ import annotations

import time

import httpx
import msgspec
import numpy as np
import pytest

from app.console import Console
from app.service.registry import Registry
from app.tools.bench_serve import ViserWsClient
from app.web.app import running
from app.web.consoles import COOKIE
from tests.polling import wait_for


@pytest.fixture(scope="module")
def server():
    reg = Registry(console_factory=Console)
    with running(reg, "127.0.0.1", 0, sessions_per_minute=1000) as srv:
        with httpx.Client(base_url=f"http://127.0.0.1:{srv.port}", timeout=30.0) as client:
            yield reg, srv, client
    reg.close()


@pytest.fixture
def session(server):
    reg, srv, client = server
    body = client.post("/api/sessions", json={"realtime": True}).json()
    yield reg.peek(body["id"]), body
    if reg.peek(body["id"]) is not None:
        reg.delete(body["id"])


def operator_cookie(client, body) -> dict:
    """Load the operator page as a browser does; the handshake headers it would then send."""
    r = client.get(body["console_url"])
    assert r.status_code == 200
    return {"Cookie": f"{COOKIE}={r.cookies[COOKIE]}"}


def drag(ws: ViserWsClient, gizmo: str, p0, target, steps: int = 10) -> None:
    ws.drag(gizmo, p0, phase="start")
    for k in range(1, steps + 1):  # the browser's 20 Hz
        ws.drag(gizmo, p0 + (np.asarray(target) - p0) * k / steps)
        time.sleep(0.05)
    ws.drag(gizmo, target, phase="end")


def test_console_and_watch_urls_are_on_the_api_port(server, session):
    _, srv, _ = server
    live, body = session
    base = f"http://127.0.0.1:{srv.port}"
    assert body["console_url"] == f"{base}/console/{live.id}/?token={body['token']}"
    assert body["watch_url"] == f"{base}/watch/{live.id}/"
    assert live.console.host == "127.0.0.1" and live.console.port != srv.port


def test_the_operator_page_needs_the_token_and_sets_a_strict_http_only_cookie(server, session):
    _, _, client = server
    live, body = session
    r = client.get(body["console_url"])
    assert r.status_code == 200 and "<html" in r.text.lower() and r.headers["cache-control"] == "no-store"
    cookie = r.headers["set-cookie"]
    assert f"{COOKIE}={body['token']}" in cookie and "HttpOnly" in cookie and "SameSite=strict" in cookie
    assert f"Path=/console/{live.id}" in cookie  # the page, its assets and its socket /console/{id}
    for url in (f"/console/{live.id}/", f"/console/{live.id}/?token=wrong"):
        denied = httpx.get(client.base_url.join(url), timeout=10.0)  # a client without the cookie
        assert denied.status_code == 403 and "<title>Operator access needed</title>" in denied.text
        assert f"/watch/{live.id}/" in denied.text
    # the cookie alone opens it again (a reload without ?token)
    again = httpx.get(client.base_url.join(f"/console/{live.id}/"), cookies={COOKIE: body["token"]}, timeout=10.0)
    assert again.status_code == 200
    # the slashless path redirects with its query
    r = client.get(f"/console/{live.id}?token={body['token']}", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == f"/console/{live.id}/?token={body['token']}"


def test_a_drag_through_the_console_socket_moves_the_robot(server, session):
    _, _, client = server
    live, body = session
    ws = ViserWsClient(body["console_url"], headers=operator_cookie(client, body))
    try:
        assert wait_for(lambda: "TransformControlsMessage" in ws.types, timeout=10.0)
        gizmo = live.console.gizmos["right"].name
        p0 = np.array(live.state().master("right").position)
        tip0 = np.array(live.state().robot("psm_right").tip.position)
        target = p0 + [0.02, 0.0, 0.01]
        drag(ws, gizmo, p0, target)
        assert wait_for(lambda: np.allclose(live.state().master("right").position, target), timeout=5.0)
        assert wait_for(lambda: np.linalg.norm(np.array(live.state().robot("psm_right").tip.position)
                                               - (tip0 + 0.5 * (target - p0))) < 1e-3, timeout=5.0)
    finally:
        ws.close()


def _unchanged(live, before) -> bool:
    s = live.state()
    return [m.inputs() for m in s.masters] == [m.inputs() for m in before.masters] and s.params == before.params and \
        [c.enabled for c in s.constraints] == [c.enabled for c in before.constraints] and not live.loop.paused


def test_the_watch_socket_refuses_every_change_and_a_wrong_token_gets_403(server, session):
    _, _, client = server
    live, body = session
    assert client.get(body["watch_url"]).status_code == 200
    watch = live.watch_console.get()
    gizmo = live.console.gizmos["left"].name
    p0 = np.array(live.state().master("left").position)
    before = live.state()
    w = ViserWsClient(body["watch_url"])
    try:
        assert wait_for(lambda: "GuiSliderMessage" in w.types, timeout=10.0)
        drag(w, gizmo, p0, p0 + [0.03, 0.0, 0.0], steps=5)
        w.drag(watch.gizmos["left"].name, p0 + [0.03, 0.0, 0.0])  # the watch view's own master frame
        # every widget of the watch panel: slider, numbers, checkboxes, buttons (reset, pause, hold)
        for h in [watch.panel.beta, watch.panel.alpha, watch.panel.reset, watch.panel.pause,
                  *watch.panel.constraints.values(), *watch.panel.clutch_toggles.values()]:
            value = not h.value if isinstance(h.value, bool) else (0.0 if isinstance(h.value, float) else True)
            w.send("GuiUpdateMessage", uuid=h._impl.uuid, updates={"value": value})
        for b in watch.panel.clutch_buttons.values():
            w.send("GuiButtonHoldMessage", uuid=b._impl.uuid, frequency=10.0)
        w.send("ShareUrlRequest")
        w.send("SceneNodeClickMessage", name=gizmo, instance_index=None, ray_origin=[0, 0, 0],
               ray_direction=[0, 0, 1], screen_pos=[0.5, 0.5])
        assert wait_for(lambda: sum(watch.gate.dropped.values()) >= 14, timeout=5.0), watch.gate.dropped
        time.sleep(0.5)
        assert _unchanged(live, before)
        assert w.closed is None  # refused, not disconnected: the viewer keeps watching
    finally:
        w.close()
    # the operator socket without the token, or with a wrong one: 403 at the handshake
    for headers in (None, {"Cookie": f"{COOKIE}=wrong"}, {"X-Operator-Token": "wrong"}):
        with pytest.raises(ConnectionError) as err:
            ViserWsClient(body["console_url"].split("?")[0], headers=headers)
        assert err.value.__cause__.response.status_code == 403
    assert _unchanged(live, before)


@pytest.mark.parametrize("message, reason", [
    ({"type": "TransformControlsUpdateMessage", "name": "x", "wxyz": [1, 0, 0, 0], "position": [float("nan"), 0, 0]},
     "expected a finite number"),
    ({"type": "TransformControlsUpdateMessage", "name": "x", "wxyz": [1, 0, 0], "position": [0, 0, 0]}, "wxyz"),
    ({"type": "GuiUpdateMessage", "uuid": "x", "updates": {"disabled": False}}, "only value may change"),
    ({"type": "GuiUpdateMessage", "uuid": "x", "updates": {"value": float("inf")}}, "finite"),
    ({"type": "ViewerCameraMessage", "wxyz": [1, 0, 0, 0]}, "missing required field"),
    ([1, 2, 3], "not a viser message"),
])
def test_a_malformed_message_closes_the_operator_socket_and_changes_nothing(server, session, message, reason):
    _, _, client = server
    live, body = session
    before = live.state()
    ws = ViserWsClient(body["console_url"], headers=operator_cookie(client, body))
    try:
        assert wait_for(lambda: ws.frames > 0, timeout=10.0)
        ws.send_raw(msgspec.msgpack.encode(message))
        assert wait_for(lambda: ws.closed is not None, timeout=5.0)
        assert ws.closed[0] == 1008 and reason in ws.closed[1], ws.closed
    finally:
        ws.close()
    assert _unchanged(live, before)


def test_a_far_away_gizmo_position_is_refused_naming_the_workspace_bound(server, session):
    _, _, client = server
    live, body = session
    ws = ViserWsClient(body["console_url"], headers=operator_cookie(client, body))
    try:
        assert wait_for(lambda: "TransformControlsMessage" in ws.types, timeout=10.0)
        before = [m.inputs() for m in live.state().masters]
        ws.drag(live.console.gizmos["left"].name, [1e308, -1e308, 0.0])
        assert wait_for(lambda: live.console.panel._error is not None, timeout=5.0)
        assert "outside the workspace bound of 2 m" in live.console.panel._error[0]
        assert [m.inputs() for m in live.state().masters] == before and ws.closed is None
    finally:
        ws.close()
