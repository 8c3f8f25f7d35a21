"""Demo links, short share links, operator and watch links, the landing page, and the
registry's console handling, with a fake console factory (no viser needed: its page is
served by a small HTTP server on loopback, relayed through /console/{id}/ and /watch/{id}/).
"""

from __future__ import annotations

import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlsplit

import pytest
from fastapi.testclient import TestClient

from app.service.registry import Registry
from app.web.app import create_app

SCENE = "dvrk_peg_transfer"


class _Page(BaseHTTPRequestHandler):
    def do_GET(self):  # noqa: N802 - http.server's name
        body = f"<html>{'watch' if self.server.read_only else 'operator'} page {self.path}</html>".encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


class FakeConsole:
    """Records how the registry builds, attaches and stops consoles; serves a one-line page."""

    made: list[FakeConsole] = []

    def __init__(self, loop, host="127.0.0.1", port=0, read_only=False, scene_choices=None,
                 on_switch_scene=None, recordings=None, device_link=None, remote=None):
        self.loop, self.host, self.read_only, self.device_link = loop, host, read_only, device_link
        self.scene_choices, self.on_switch_scene = scene_choices, on_switch_scene
        self.http = ThreadingHTTPServer((host, port), _Page)
        self.http.read_only = read_only
        self.port = self.http.server_address[1]
        threading.Thread(target=self.http.serve_forever, daemon=True).start()
        self.attached, self.stopped = [loop], False
        FakeConsole.made.append(self)

    @property
    def url(self):
        return f"http://{self.host}:{self.port}/"

    def attach(self, loop):
        self.attached.append(loop)
        self.loop = loop

    def client_count(self):
        return 0

    def admit(self, raw):
        return False, None

    def stop(self):
        self.stopped = True
        self.http.shutdown()
        self.http.server_close()


@pytest.fixture
def registry():
    FakeConsole.made.clear()
    reg = Registry(console_factory=FakeConsole, max_sessions=8)
    yield reg
    reg.close()


@pytest.fixture
def client(registry):
    with TestClient(create_app(registry, sessions_per_minute=10_000), raise_server_exceptions=False) as c:
        yield c


def open_link(client, url):
    """Follow a demo or share link to the operator console: (session id, token)."""
    r = client.get(url, follow_redirects=False)
    assert r.status_code == 303, r.text
    loc = urlsplit(r.headers["location"])
    assert loc.path.startswith("/console/") and loc.path.endswith("/")
    return loc.path.split("/")[2], parse_qs(loc.query)["token"][0]


def state(client, sid):
    return client.get(f"/api/sessions/{sid}/state").json()


def enabled(s, cid):
    return next(c for c in s["constraints"] if c["id"] == cid)["enabled"]


# ------------------------------------------------------------------ demo links
def test_demo_link_opens_a_new_realtime_session_in_that_configuration(client, registry):
    sid, token = open_link(client, f"/demo/{SCENE}?beta=0.99&eta=40&disable=shaft_shaft")
    live = registry.peek(sid)
    assert live.is_realtime and live.origin == "demo"
    s = state(client, sid)
    assert s["params"]["beta"] == 0.99 and s["params"]["eta"] == 40.0
    assert enabled(s, "shaft_shaft") is False and enabled(s, "left_tip_board") is True
    # the operator link carries the token; the old /operate link ends at the same console
    r = client.get(f"/operate/{sid}?token={token}", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == f"/console/{sid}/?token={token}"
    page = client.get(f"/console/{sid}/?token={token}")
    assert page.status_code == 200 and page.text == "<html>operator page /</html>"
    assert live.console.read_only is False


def test_demo_link_with_master_pose_and_constraint_options(client, registry):
    sid, _ = open_link(client, f"/demo/{SCENE}?constraint.left_tip_board=off&master.left=-0.13,-0.1,0.06"
                               "&motion_scale=0.25&solver=daqp")
    s = state(client, sid)
    assert enabled(s, "left_tip_board") is False
    left = next(m for m in s["masters"] if m["name"] == "left")
    assert left["position"] == [-0.13, -0.1, 0.06] and left["motion_scale"] == 0.25
    assert s["solver"]["name"] == "daqp"


def test_demo_link_does_not_touch_other_sessions(client, registry):
    a, _ = open_link(client, f"/demo/{SCENE}?beta=0.99")
    b, _ = open_link(client, f"/demo/{SCENE}?beta=0.01")
    assert a != b
    assert state(client, a)["params"]["beta"] == 0.99 and state(client, b)["params"]["beta"] == 0.01


@pytest.mark.parametrize("query, field", [
    ("beta=2", "beta"), ("beta=nan", "beta"), ("eta=inf", "eta"), ("beta=high", "beta"),
    ("disable=nope", "constraints"), ("solver=magic", "solver"), ("color=red", "color"),
    ("master.left=1,2", "master"), ("master.nobody=0,0,0", "masters"), ("master.left=0,0,0,0,0,0,0", "masters"),
    ("constraint.shaft_shaft=maybe", "constraint"), ("master.left=1e308,-1e308,0", "position"),
])
def test_bad_demo_link_is_a_4xx_and_creates_nothing(client, registry, query, field):
    r = client.get(f"/demo/{SCENE}?{query}", follow_redirects=False)
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["field"].split(".")[0] == field and body["allowed"], body
    assert registry.list() == []


def test_demo_link_to_an_unknown_scene_is_a_404(client):
    r = client.get("/demo/nope", follow_redirects=False)
    assert r.status_code == 404 and SCENE in r.json()["allowed"]


def test_the_papers_demo_links_all_open_with_their_beta(client, registry):
    from app.sim.scene import load_scene

    for beta in (0.5, 0.99, 0.01):
        sid, _ = open_link(client, f"/demo/{SCENE}?beta={beta}")
        assert state(client, sid)["params"]["beta"] == beta
    sid, _ = open_link(client, "/demo/infant_peg_transfer")  # the paper's second experiment, built in
    s = state(client, sid)
    assert s["scene"] == "infant_peg_transfer"
    assert s["params"]["beta"] == load_scene("infant_peg_transfer").controller.beta


# ------------------------------------------------------------------ share links
def test_share_link_reproduces_the_current_configuration_in_a_new_session(client, registry):
    body = client.post("/api/sessions", json={"realtime": False}).json()
    h = {"X-Operator-Token": body["token"]}
    client.patch(f"/api/sessions/{body['id']}/params", headers=h, json={"beta": 0.99, "motion_scale": 0.25})
    client.patch(f"/api/sessions/{body['id']}/constraints/shaft_shaft", headers=h, json={"enabled": False})
    share = client.post(f"/api/sessions/{body['id']}/share").json()
    assert share["configuration"] == {"scene": SCENE, "overrides": {
        "beta": 0.99, "motion_scale": 0.25, "constraints": {"shaft_shaft": False}}}
    assert share["share_url"] == client.get(f"/api/sessions/{body['id']}").json()["share_url"]
    sid, token = open_link(client, urlsplit(share["share_url"]).path)
    assert sid != body["id"] and token != body["token"]
    s = state(client, sid)
    assert s["params"]["beta"] == 0.99 and enabled(s, "shaft_shaft") is False
    assert {m["motion_scale"] for m in s["masters"]} == {0.25}
    assert registry.peek(sid).is_realtime and registry.peek(sid).origin == "share"
    # the long form of the same configuration gives the same state
    sid2, _ = open_link(client, urlsplit(share["demo_url"]).path + "?" + urlsplit(share["demo_url"]).query)
    s2 = state(client, sid2)
    assert s2["params"] == s["params"] and [c["enabled"] for c in s2["constraints"]] == \
        [c["enabled"] for c in s["constraints"]]
    # the original session was not touched
    assert state(client, body["id"])["params"]["beta"] == 0.99


def test_share_url_at_creation_opens_the_creation_configuration(client):
    body = client.post("/api/sessions", json={"realtime": False, "overrides": {"beta": 0.01}}).json()
    sid, _ = open_link(client, urlsplit(body["share_url"]).path)
    assert state(client, sid)["params"]["beta"] == 0.01


def test_unknown_share_code_is_a_404(client):
    r = client.get("/d/doesnotexist", follow_redirects=False)
    assert r.status_code == 404 and r.json()["field"] == "code"


# ------------------------------------------------------------------ watch and operate
def test_watch_link_gives_a_read_only_console_without_the_token(client, registry):
    body = client.post("/api/sessions", json={"realtime": True}).json()
    live = registry.peek(body["id"])
    assert not live.watch_console.built  # lazily, on the first watch request
    r = client.get(f"/watch/{body['id']}", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == f"/watch/{body['id']}/"
    r = client.get(f"/watch/{body['id']}/")
    assert r.status_code == 200 and r.text == "<html>watch page /</html>"
    assert live.watch_console.built and live.watch_console.read_only is True
    assert live.watch_console.on_switch_scene is None
    # a second watcher shares the same watch console
    client.get(f"/watch/{body['id']}/")
    assert sum(c.read_only for c in FakeConsole.made) == 1


def test_watch_link_cannot_change_the_session(client, registry):
    """Everything a watcher has (the watch link, the session id, public listings) gives no
    operator token: each mutation through the operator routes is a 403 and changes nothing."""
    body = client.post("/api/sessions", json={"realtime": True}).json()
    sid = body["id"]
    client.get(f"/watch/{sid}/")
    public = client.get("/api/sessions").text + client.get(f"/api/sessions/{sid}").text
    assert body["token"] not in public
    before = registry.peek(sid).state().params
    for method, path, payload in [
        ("PUT", "masters/left/pose", {"position": [0, 0, 0], "wxyz": [1, 0, 0, 0]}),
        ("PUT", "masters/left/clutch", {"engaged": True}),
        ("PATCH", "params", {"beta": 0.0}),
        ("PATCH", "constraints/shaft_shaft", {"enabled": False}),
        ("POST", "reset", None), ("POST", "pause", None), ("DELETE", "", None),
    ]:
        r = client.request(method, f"/api/sessions/{sid}/{path}".rstrip("/"), json=payload)
        assert r.status_code == 403 and r.json()["field"] == "token", (method, path, r.text)
    assert client.get(f"/operate/{sid}", follow_redirects=False).status_code == 403
    assert client.get(f"/operate/{sid}?token=guess", follow_redirects=False).status_code == 403
    for url in (f"/console/{sid}/", f"/console/{sid}/?token=guess"):
        r = client.get(url)
        assert r.status_code == 403 and r.headers["content-type"].startswith("text/html")
        assert "operator token" in r.text and f"/watch/{sid}/" in r.text and "operator page" not in r.text
    live = registry.peek(sid)
    assert live is not None and not live.loop.paused
    assert live.state().params == before
    assert all(m.clutch is False for m in live.state().masters)


def test_watch_of_a_stepped_session_is_a_409(client):
    body = client.post("/api/sessions", json={"realtime": False}).json()
    r = client.get(f"/watch/{body['id']}/", follow_redirects=False)
    assert r.status_code == 409 and "not realtime" in r.json()["error"]


def test_operate_without_consoles_is_a_clear_404():
    reg = Registry(console_factory=None)
    with TestClient(create_app(reg)) as c:
        body = c.post("/api/sessions", json={"realtime": True}).json()
        r = c.get(f"/operate/{body['id']}?token={body['token']}", follow_redirects=False)
        assert r.status_code == 404 and "without consoles" in r.json()["error"]
        r = c.get(f"/console/{body['id']}/?token={body['token']}")
        assert r.status_code == 404 and "without consoles" in r.json()["error"]
        assert c.get(f"/watch/{body['id']}/", follow_redirects=False).status_code == 404
    reg.close()


# ------------------------------------------------------------------ registry and consoles
def test_each_realtime_session_gets_an_operator_console_and_delete_stops_it(client, registry):
    body = client.post("/api/sessions", json={"realtime": True}).json()
    live = registry.peek(body["id"])
    op = live.console
    assert op is not None and op.read_only is False and op.loop is live.loop
    assert op.scene_choices and SCENE in op.scene_choices
    client.get(f"/watch/{body['id']}/")
    watch, thread = live.watch_console.get(), live.loop._thread
    client.delete(f"/api/sessions/{body['id']}", headers={"X-Operator-Token": body["token"]})
    assert op.stopped and watch.stopped and not thread.is_alive()


def test_the_operator_console_links_each_masters_gamepad_page_which_needs_the_token(client, registry):
    from urllib.parse import urljoin

    sid, token = open_link(client, "/demo/dvrk_peg_transfer")
    console = registry.peek(sid).console
    link = console.device_link("left")
    page = urljoin(f"http://testserver/console/{sid}/", link)  # relative to the console's page
    assert page == f"http://testserver/device/{sid}/left?token={token}"
    r = client.get(page)
    assert r.status_code == 200 and f'<meta name="vfi-session" content="{sid}">' in r.text
    assert 'src="static/device.js"' in r.text and r.headers["referrer-policy"] == "no-referrer"
    assert client.get(f"/device/{sid}/left").status_code == 403
    assert client.get(f"/device/{sid}/left?token=wrong").status_code == 403
    assert client.get(f"/device/{sid}/middle?token={token}").status_code == 404
    assert client.get(f"/device/nope/left?token={token}").status_code == 404
    assert client.get("/static/device.js").status_code == 200


def test_stepped_sessions_have_no_console_and_no_thread(client, registry):
    body = client.post("/api/sessions", json={"realtime": False}).json()
    live = registry.peek(body["id"])
    assert live.console is None and not live.is_realtime and not hasattr(live.loop, "_thread")
    assert all(c.loop.realtime for c in FakeConsole.made)


def test_scene_switch_from_the_console_replaces_the_sessions_realtime_loop(client, registry):
    from app.sim.scene import scene_ids

    other = [s for s in scene_ids() if s != SCENE]
    assert other, "the built-in scenes are more than one"
    body = client.post("/api/sessions", json={"realtime": True}).json()
    live = registry.peek(body["id"])
    client.get(f"/watch/{body['id']}/")
    old = live.loop
    new = live.console.on_switch_scene(other[0])
    assert live.loop is new and new.scene.id == other[0]
    assert old._thread is None and new._thread.is_alive()
    assert live.watch_console.attached[-1] is new
    assert state(client, body["id"])["scene"] == other[0]


def test_a_console_that_fails_to_start_is_a_503_naming_why_and_the_session_runs_on():
    class Broken(FakeConsole):
        def __init__(self, *a, **k):
            raise OSError("no port")

    reg = Registry(console_factory=Broken, max_sessions=2)
    with TestClient(create_app(reg), raise_server_exceptions=False) as c:
        body = c.post("/api/sessions", json={"realtime": True}).json()  # its console is built when opened
        r = c.get(body["console_url"])
        assert r.status_code == 503 and "OSError: no port" in r.json()["error"] and "Traceback" not in r.text
        assert c.get(f"/api/sessions/{body['id']}/state").json()["control"]["state"] == "running"
        r = c.delete(f"/api/sessions/{body['id']}", headers={"X-Operator-Token": body["token"]})
        assert r.status_code == 200 and reg.list() == [] and reg._pending == 0
    reg.close()


def test_startup_session_cannot_be_deleted(registry, client):
    live = registry.create(SCENE, realtime=False, pinned=True, origin="startup", session_id="default")
    r = client.delete("/api/sessions/default", headers={"X-Operator-Token": live.token})
    assert r.status_code == 409 and registry.peek("default") is live


# ------------------------------------------------------------------ landing page
def test_landing_page_lists_the_papers_demos_and_links_to_docs(client):
    r = client.get("/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    html = r.text
    assert '<base href="/">' in html  # every link below is relative to the app's prefix
    for link in (f'href="demo/{SCENE}?beta=0.5"', f'href="demo/{SCENE}?beta=0.99"', f'href="demo/{SCENE}?beta=0.01"',
                 'href="demo/infant_peg_transfer"', 'href="docs"'):
        assert link in html
    assert client.get("/static/app.js").status_code == 200
    assert client.get("/static/style.css").status_code == 200
    js = client.get("/static/app.js").text
    assert '"api/scenes"' in js and "picture_url" in js


def test_every_scene_has_a_picture_and_a_description_for_the_landing_page(client):
    for s in client.get("/api/scenes").json():
        assert s["description"]
        r = client.get(s["picture_url"])
        assert r.status_code == 200 and r.text.startswith("<svg")
