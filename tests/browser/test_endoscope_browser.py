"""The endoscope view in a real browser: the console (through the API's one port) with its
Teleoperation folder; ticking "Endoscope view" puts chromium's camera at the scene camera's pose
with its field of view (the browser reports its camera back: the server sees it there), and
unticking gives the browser its own view back. Screenshots in test-artifacts/endoscope.png
(through the endoscope) and console_teleop_panel.png (the panel)."""

from __future__ import annotations

import numpy as np

from tests.browser.test_console_browser import VIEWPORT, _rgb, _settle
from tests.polling import wait_for


def test_the_endoscope_toggle_moves_the_browsers_camera_and_back(browser, one_port, artifacts):
    c, loop, console_url, _ = one_port
    page = browser.new_page(viewport=VIEWPORT)
    try:
        page.goto(console_url)
        page.wait_for_selector("canvas", timeout=30_000)
        page.get_by_text("Endoscope view", exact=True).wait_for(timeout=30_000)
        assert wait_for(lambda: len(c.server.get_clients()) >= 1, timeout=10.0)
        _settle(page)
        client = next(iter(c.server.get_clients().values()))
        own = np.array(client.camera.position)
        normal = _rgb(page.screenshot(timeout=60_000))
        for label in ("Operator present", "Align left", "Lock left translation", "left jaw (rad)"):
            assert label in page.inner_text("body")
        page.get_by_text("Endoscope view", exact=True).click()
        cam = loop.snapshot().camera
        assert wait_for(lambda: np.allclose(client.camera.position, cam.position, atol=1e-6), timeout=10.0)
        assert abs(client.camera.fov - cam.fov) < 1e-6
        _settle(page, min_s=1.0)
        scope = _rgb(page.screenshot(path=str(artifacts / "endoscope.png"), timeout=60_000))
        assert np.abs(scope - normal).mean() > 5.0, "the view did not change"
        page.get_by_text("Endoscope view", exact=True).click()
        assert wait_for(lambda: np.allclose(client.camera.position, own, atol=1e-6), timeout=10.0)
        page.get_by_text("Teleoperation", exact=True).scroll_into_view_if_needed()
        page.screenshot(path=str(artifacts / "console_teleop_panel.png"), timeout=60_000)
    finally:
        page.close()
