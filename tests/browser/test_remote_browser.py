"""A session's remote arms in chromium, through the API's one port: the panel shows each remote arm, its
operating state and why it holds, and the setpoint ghost is drawn where the arm's setpoint puts it.
The links are real ``ArmGate``s fed with samples (tests/app/web/remote_links.py). Screenshots:
test-artifacts/remote_ghost.png (the ghost shown), remote_panel.png (the panel) and remote_no_ghost.png (no
setpoint)."""

from __future__ import annotations

import math
import time

import httpx
import numpy as np
import pytest

from tests.app.web.remote_links import dvrk_links
from tests.browser.test_console_browser import VIEWPORT, _project, _rgb, _settle
from tests.polling import wait_for


@pytest.fixture(scope="module")
def remote_session():
    """A realtime session served as `vfi-teleop serve` serves it, its PSMs remote: psm_left was enabled,
    engaged and sent a setpoint, then a NaN measurement made it hold; psm_right is DISABLED."""
    from app.console import Console
    from app.service.registry import Registry
    from app.web.app import running

    reg = Registry(console_factory=Console)
    try:
        with running(reg, "127.0.0.1", 0) as srv:
            body = httpx.post(f"http://127.0.0.1:{srv.port}/api/sessions", json={"realtime": True}, timeout=60).json()
            live = reg.peek(body["id"])
            links = dvrk_links(live.loop.rig, {"psm_left": "/PSM1", "psm_right": "/PSM2"}, {"left": "/MTML"},
                               stale_after=60.0)
            robot = live.loop.rig.robots[0]
            q = np.array(live.state().robots[0].q)
            links.state("psm_left", "ENABLED", True)
            links.state("psm_right", "DISABLED", False)
            for k in range(1, 4):
                assert links.measure("psm_left", q, stamp=0.01 * k) is None
            assert links.engage("psm_left") is None
            setpoint = q.copy()
            setpoint[0] += 0.35  # the outer yaw: the whole arm turns, a ghost beside the arm
            assert links.send("psm_left", setpoint)
            bad = q.copy()
            bad[1] = math.nan
            assert links.measure("psm_left", bad, stamp=0.04) is not None
            live.remote = links
            yield live, body, links, robot, setpoint
    finally:
        reg.close()


def _shaft_pixels(cam, ghost, n: int = 7) -> np.ndarray:
    """Pixels of n points along the ghost's tool shaft (the end at the arm to the tool) in a browser's camera."""
    a, b = ghost.shaft()
    return np.array([_project(cam, a + (b - a) * k / (n - 1)) for k in range(n)])


def test_the_panel_shows_the_remote_arms_and_why_they_hold_and_the_ghost_is_drawn(browser, remote_session, artifacts):
    live, body, links, robot, setpoint = remote_session
    pg = browser.new_page(viewport=VIEWPORT)
    try:
        pg.goto(body["console_url"])
        pg.wait_for_selector("canvas", timeout=60_000)
        pg.get_by_text("Remote arms and masters").first.wait_for(timeout=60_000)
        _settle(pg)
        c = live.console.get()
        frame, ghost = c.remote_panel.ghosts["psm_left"]
        assert wait_for(lambda: frame.visible, timeout=10.0)
        time.sleep(1.0)
        shown = _rgb(pg.screenshot(path=str(artifacts / "remote_ghost.png"), timeout=60_000))
        text = pg.inner_text("body")
        for words in ("psm_left", "/PSM1", "state ENABLED", "homed yes", "holds: /PSM1/measured_js: a position is "
                      "not finite", "psm_right", "/PSM2", "state DISABLED", "homed no", "holds: not engaged yet",
                      "Enable psm_left", "Home psm_right", "/MTML", "holds: operator_present released"):
            assert words in text, words
        colours = pg.evaluate("() => [...document.querySelectorAll('span')].filter(e => e.textContent.includes("
                              "'a position is not finite')).map(e => getComputedStyle(e).color)")
        assert "rgb(192, 57, 43)" in colours, colours  # red: remote_panel.RED = #c0392b
        pg.get_by_text("Remote arms and masters").first.scroll_into_view_if_needed()
        pg.screenshot(path=str(artifacts / "remote_panel.png"), timeout=60_000)

        links.setpoints["psm_left"] = None  # no setpoint: no ghost
        assert wait_for(lambda: not frame.visible, timeout=10.0)
        time.sleep(2.0)
        plain = _rgb(pg.screenshot(path=str(artifacts / "remote_no_ghost.png"), timeout=60_000))
        cam = next(iter(c.server.get_clients().values())).camera
        px = _shaft_pixels(cam, ghost)
    finally:
        pg.close()
    view = int(0.66 * VIEWPORT["width"])  # left of the panel: the 3D view
    changed = np.abs(shown[:, :view] - plain[:, :view]).sum(axis=2) > 30.0
    ys, xs = np.nonzero(changed)
    assert xs.size > 800, f"only {xs.size} pixels changed with the ghost: it is not drawn"
    # the ghost's shaft is where the changed pixels are, and they are tinted toward the ghost's blue
    inside = [(int(x), int(y)) for x, y in px if 4 <= x < view - 4 and 4 <= y < VIEWPORT["height"] - 4]
    assert len(inside) >= 3, f"the ghost's shaft is outside the view: {px.round()}"
    hits = [bool(changed[y - 4:y + 5, x - 4:x + 5].any()) for x, y in inside]
    assert sum(hits) >= len(hits) - 1, f"shaft pixels {inside}: changed around them {hits}"
    d = shown[ys, xs] - plain[ys, xs]
    assert (d[:, 2] - d[:, 0]).mean() > 10.0, "the changed pixels are not the ghost's blue"
