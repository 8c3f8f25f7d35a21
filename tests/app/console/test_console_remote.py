"""The remote panel of the real console, served through the API's one port as ``vfi-teleop serve`` does:
each remote arm's and master's status read from real ``ArmGate``s fed with samples, Enable and Home on
the operator console only (a button pressed over the websocket reaches ``request_state`` once; the
watch console has no buttons and its gate drops the operator's button message), and the setpoint
ghost posed where the controller's kinematics put the robot at those joints."""

from __future__ import annotations

import math

import httpx
import msgspec
import numpy as np
import pytest

from app.bridge.remote.status import LinkStatus
from app.console import Console
from app.console.remote_panel import AMBER, GHOST_OPACITY, RED, severity, status_html
from app.service.registry import Registry
from app.tools.bench_serve import ViserWsClient
from app.web.app import running
from app.web.consoles import COOKIE
from tests.app.web.remote_links import dvrk_links
from tests.polling import wait_for


@pytest.fixture(scope="module")
def served():
    """A realtime session with its PSMs remote (/PSM1, /PSM2) and its left master (/MTML): (live, body, links)."""
    reg = Registry(console_factory=Console)
    with running(reg, "127.0.0.1", 0, sessions_per_minute=1000) as srv:
        with httpx.Client(base_url=f"http://127.0.0.1:{srv.port}", timeout=60.0) as client:
            body = client.post("/api/sessions", json={"realtime": True}).json()
            live = reg.peek(body["id"])
            live.remote = dvrk_links(live.loop.rig, {"psm_left": "/PSM1", "psm_right": "/PSM2"}, {"left": "/MTML"},
                                     stale_after=60.0)  # no test here depends on how fast it runs
            assert client.get(body["console_url"]).status_code == 200  # builds the operator console
            assert client.get(body["watch_url"]).status_code == 200
            yield live, body, live.remote, client
    reg.close()


def panel_of(live, watch: bool = False):
    c = (live.watch_console if watch else live.console).get()
    assert wait_for(lambda: set(c.remote_panel.texts) == {"psm_left", "psm_right", "left"}, timeout=20.0)
    return c.remote_panel


def feed(links, arm: str, q, n: int = 3) -> None:
    """n measured_js samples of q, stamped 10 ms apart (received now)."""
    for _ in range(n):
        links._stamp = getattr(links, "_stamp", 0.0) + 0.01
        assert links.measure(arm, q, stamp=links._stamp) is None


def tab(url: str, headers: dict | None = None) -> ViserWsClient:
    """A websocket client that, like a browser tab, tells its camera first (viser counts a client as
    connected, and runs its widgets' callbacks, from then on)."""
    ws = ViserWsClient(url, headers=headers)
    ws.send("ViewerCameraMessage", wxyz=[1.0, 0.0, 0.0, 0.0], position=[0.3, -0.4, 0.3], fov=0.8, near=0.01, far=100.0,
            image_height=600, image_width=800, look_at=[0.0, 0.0, 0.0], up_direction=[0.0, 0.0, 1.0])
    return ws


def shown(panel, name: str) -> str:
    return panel.texts[name].content


def test_the_panel_shows_each_link_s_transport_state_rate_and_why_it_holds(served):
    live, _, links, _ = served
    op, watch = panel_of(live), panel_of(live, watch=True)
    q = np.array(live.loop.rig.robots[0].q_home)
    links.state("psm_left", "DISABLED", False)
    for p in (op, watch):
        assert wait_for(lambda p=p: "DISABLED" in shown(p, "psm_left"), timeout=10.0)
        text = shown(p, "psm_left")
        assert "ros1" in text and "/PSM1" in text and "homed no" in text
        assert f'color:{RED}' in text and "holds: not engaged yet" in text  # a disabled arm: red
    links.state("psm_left", "ENABLED", True)
    feed(links, "psm_left", q)
    assert wait_for(lambda: "homed yes" in shown(op, "psm_left") and "measured_js 100 Hz" in shown(op, "psm_left"),
                    timeout=10.0)
    assert f"color:{AMBER}" in shown(op, "psm_left")  # enabled and fresh: it waits for the operator, amber
    bad = q.copy()
    bad[0] = math.nan
    assert links.engage("psm_left") is None
    assert links.measure("psm_left", bad, stamp=links._stamp + 0.01) is not None
    assert wait_for(lambda: "a position is not finite" in shown(op, "psm_left"), timeout=10.0)
    assert f"color:{RED}" in shown(op, "psm_left") and "/PSM1/measured_js" in shown(op, "psm_left")
    # the master: the operator away (amber), then a saturated force
    assert "holds: operator_present released" in shown(op, "left") and f"color:{AMBER}" in shown(op, "left")
    links.master_sample("left", stamp=1.0)
    links.force("left", [0.0, 0.0, -46.0])
    assert wait_for(lambda: "force saturated" in shown(op, "left"), timeout=10.0)


def test_the_status_text_and_its_colour_follow_the_status():
    s = LinkStatus("psm1", "arm", "ros2", "/PSM1", "ENABLED", True, 99.6, 0.0123, None, (0.1,) * 7)
    assert severity(s) is None and "commanded" in status_html(s) and "age 12 ms" in status_html(s)
    assert "measured_js 100 Hz" in status_html(s) and "ros2" in status_html(s)
    stale = LinkStatus("psm1", "arm", "ros1", "/PSM1", "ENABLED", True, 100.0, 0.06, "measured_js stale: 60.0 ms old")
    assert severity(stale) == RED
    waiting = LinkStatus("psm1", "arm", "ros1", "/PSM1", "ENABLED", True, 100.0, 0.01, "not engaged yet")
    assert severity(waiting) == AMBER
    odd = LinkStatus("<b>x</b>", "arm", "ros1", "/PSM1", None, None, math.nan, None, "no operating_state <yet>")
    assert "<b>x</b>" not in status_html(odd) and "&lt;yet&gt;" in status_html(odd) and "? Hz" in status_html(odd)


def test_enable_and_home_only_on_the_operator_console_and_a_press_reaches_request_state_once(served):
    live, body, links, client = served
    op, watch = panel_of(live), panel_of(live, watch=True)
    assert set(op.buttons) == {(a, c) for a in ("psm_left", "psm_right") for c in ("enable", "home")}
    assert watch.buttons == {}  # a watch console: the panel, no buttons
    enable = op.buttons[("psm_left", "enable")]._impl.uuid
    message = msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": enable, "updates": {"value": True}})
    assert live.watch_console.get().admit(message) == (False, None)  # the watch gate drops a button press
    assert live.console.get().admit(message) == (True, None)
    links.requests.clear()
    cookie = {"Cookie": f"{COOKIE}={client.get(body['console_url']).cookies[COOKIE]}"}
    clients = len(live.console.get().server.get_clients())
    w = tab(body["watch_url"])
    ws = tab(body["console_url"].split("?")[0], headers=cookie)
    try:
        assert wait_for(lambda: "GuiButtonMessage" in w.types and "GuiButtonMessage" in ws.types, timeout=20.0)
        assert wait_for(lambda: len(live.console.get().server.get_clients()) > clients, timeout=20.0)
        w.send("GuiUpdateMessage", uuid=enable, updates={"value": True})  # a watch tab tries the operator's button
        ws.send("GuiUpdateMessage", uuid=op.buttons[("psm_right", "home")]._impl.uuid, updates={"value": True})
        assert wait_for(lambda: links.requests == [("psm_right", "home")], timeout=10.0), links.requests
        ws.send("GuiUpdateMessage", uuid=enable, updates={"value": True})
        assert wait_for(lambda: len(links.requests) == 2, timeout=10.0)
        assert links.requests == [("psm_right", "home"), ("psm_left", "enable")]  # once each, the right command
        assert w.closed is None  # the watch tab was refused, not disconnected
    finally:
        w.close()
        ws.close()


def test_a_refused_request_is_a_notification_not_an_exception(served):
    live, _, links, _ = served
    op = panel_of(live)
    op.request("psm_left", "disable")  # not an operator's request: the link refuses it
    c = live.console.get()
    assert c.panel._error is not None and "disable psm_left" in c.panel._error[0] and "allowed" in c.panel._error[0]


def test_the_setpoint_ghost_is_the_robot_at_the_setpoint_joints_and_hidden_without_one(served):
    live, _, links, _ = served
    op = panel_of(live)
    frame, ghost = op.ghosts["psm_right"]
    assert not frame.visible  # nothing sent yet
    robot = live.loop.rig.robots[1]
    q = np.array(robot.q_home)
    links.state("psm_right", "ENABLED", True)
    feed(links, "psm_right", q)
    assert links.engage("psm_right") is None
    setpoint = q + np.linspace(0.05, -0.05, robot.n) * (robot.q_max - robot.q_min) / 4
    assert links.send("psm_right", setpoint)
    assert wait_for(lambda: frame.visible, timeout=10.0)
    a, b = ghost.shaft()
    k = robot.kinematics(setpoint)  # the controller's kinematics at the setpoint
    np.testing.assert_allclose(a, k.shaft.a.t, atol=1e-9)
    np.testing.assert_allclose(b, k.shaft.b.t, atol=1e-9)
    measured = live.console.get().robots[1]  # the robot itself stays at the session's q
    assert not np.allclose(measured.shaft()[1], k.shaft.b.t, atol=1e-3)
    assert ghost.meshes and all(m.opacity == GHOST_OPACITY for m in ghost.meshes)
    links.setpoints["psm_right"] = None
    assert wait_for(lambda: not frame.visible, timeout=10.0)


def test_links_that_cannot_tell_are_shown_in_red_and_the_panel_comes_back_when_they_answer(served):
    live, _, links, _ = served
    op = panel_of(live)
    links.statuses = lambda: 1 / 0  # an instance attribute hides the method
    try:
        assert wait_for(lambda: "failed" in op.texts and "ZeroDivisionError" in op.texts["failed"].content,
                        timeout=10.0)
        assert f"color:{RED}" in op.texts["failed"].content
        frames = live.console.get().frames
        assert wait_for(lambda: live.console.get().frames > frames + 5)  # the console keeps rendering
    finally:
        del links.statuses
    assert wait_for(lambda: "failed" not in op.texts and set(op.buttons) == {
        (a, c) for a in ("psm_left", "psm_right") for c in ("enable", "home")}, timeout=10.0)
