"""The gamepad page in a real browser: Debian's chromium via Playwright opens /device/{id}/left
with the operator token; a scripted stand-in for navigator.getGamepads (a standard-mapping pad
whose sticks and buttons the test sets) is all that is faked. The page's own code reads it,
streams samples to the device socket, and the robot moves; button A clutches, the right
trigger opens the jaw, and the force of the replies is shown. The screenshot is kept in
test-artifacts/device.png."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from app.service.registry import Registry
from app.web.app import running
from tests.polling import wait_for

SCRIPTED_PAD = """
(() => {
  const buttons = Array.from({ length: 17 }, () => ({ pressed: false, touched: false, value: 0 }));
  window.__pad = { id: "Scripted gamepad (STANDARD GAMEPAD)", index: 0, connected: true, mapping: "standard",
                   timestamp: 0, axes: [0, 0, 0, 0], buttons, vibrationActuator: null };
  Object.defineProperty(Navigator.prototype, "getGamepads", { value: () => [window.__pad, null, null, null],
                                                             configurable: true });
})();
"""


@pytest.fixture(scope="module")
def served():
    reg = Registry(console_factory=None)
    try:
        with running(reg, "127.0.0.1", 0) as srv:
            base = f"http://127.0.0.1:{srv.port}"
            body = httpx.post(f"{base}/api/sessions", json={"realtime": True}, timeout=60).json()
            yield base, body["id"], body["token"]
    finally:
        reg.close()


def state(base, sid) -> dict:
    return httpx.get(f"{base}/api/sessions/{sid}/state", timeout=10).json()


def left(s: dict) -> tuple[dict, dict]:
    return next(m for m in s["masters"] if m["name"] == "left"), next(r for r in s["robots"] if r["name"] == "psm_left")


def test_a_scripted_gamepad_moves_the_robot_through_the_page(browser, served, artifacts):
    base, sid, token = served
    page = browser.new_page(viewport={"width": 900, "height": 700})
    page.add_init_script(SCRIPTED_PAD)
    try:
        page.goto(f"{base}/device/{sid}/left?token={token}")
        page.wait_for_function("document.getElementById('connection').textContent === 'connected'", timeout=30_000)
        page.wait_for_function("document.getElementById('input').textContent.startsWith('Scripted gamepad')")
        m0, r0 = left(state(base, sid))
        page.evaluate("window.__pad.axes[0] = 0.8")  # left stick to the right: master +x
        assert wait_for(lambda: left(state(base, sid))[0]["position"][0] > m0["position"][0] + 0.03, timeout=10.0)
        page.evaluate("window.__pad.axes[0] = 0")
        m1, _ = left(state(base, sid))
        assert abs(m1["position"][1] - m0["position"][1]) < 1e-9 and abs(m1["position"][2] - m0["position"][2]) < 1e-9
        # the tool follows: half the master's motion along x (motion scale 1/2)
        assert wait_for(lambda: left(state(base, sid))[1]["tip"]["position"][0] - r0["tip"]["position"][0]
                        > 0.4 * (left(state(base, sid))[0]["position"][0] - m0["position"][0]), timeout=10.0)
        assert m1["poses"] > 20 and m1["state"] == "following"
        # the right trigger opens the jaw, button A holds the clutch
        page.evaluate("window.__pad.buttons[7].value = 1.0; window.__pad.buttons[7].pressed = true")
        assert wait_for(lambda: left(state(base, sid))[0]["jaw_command"] == pytest.approx(1.396), timeout=5.0)
        page.evaluate("window.__pad.buttons[0].pressed = true")
        assert wait_for(lambda: left(state(base, sid))[0]["state"] == "clutched", timeout=5.0)
        page.evaluate("window.__pad.buttons[0].pressed = false")
        assert wait_for(lambda: left(state(base, sid))[0]["state"] == "following", timeout=5.0)
        # the page shows each period's reply: state, force, tip
        page.wait_for_function("document.getElementById('state').textContent === 'following'")
        assert page.text_content("#force").endswith(" N") and "mm" in page.text_content("#tip")
        assert np.isfinite(float(page.text_content("#rtt").split()[0]))
        page.screenshot(path=str(artifacts / "device.png"))
    finally:
        page.close()


def test_the_page_without_the_token_is_refused(browser, served):
    base, sid, _ = served
    page = browser.new_page()
    try:
        r = page.goto(f"{base}/device/{sid}/left")
        assert r.status == 403 and "operator link" in page.content()
    finally:
        page.close()
