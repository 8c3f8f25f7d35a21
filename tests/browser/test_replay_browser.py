"""The replay console in chromium: `vfi-teleop replay FILE.mcap` serves it; it renders, and
its timeline (the slider, dragged in the page; Play) moves the robots as recorded.
Screenshots: test-artifacts/replay_start.png, replay_end.png."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from app.tools.replay_cli import serve_replay
from tests.app.recording.test_recording_mcap import record
from tests.browser.test_console_browser import VIEWPORT, _rgb, _settle
from tests.polling import wait_for


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    path = record(tmp_path_factory.mktemp("replay") / "moves.mcap", step_m=0.0015)
    from app.service.serve import bind_socket

    sock = bind_socket("127.0.0.1", 0)
    port = sock.getsockname()[1]
    sock.close()
    ready, stop, out = threading.Event(), threading.Event(), {}

    def serve():
        import contextlib
        import io

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            out["rc"] = serve_replay(str(path), "127.0.0.1", port, ready, stop)
        out["stdout"] = buf.getvalue()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    assert ready.wait(60)
    yield f"http://127.0.0.1:{port}/"
    stop.set()
    t.join(10)
    assert out["rc"] == 0 and "console: http://127.0.0.1:" in out["stdout"]


def _scene_part(png: bytes) -> np.ndarray:
    img = _rgb(png)
    return img[:, : int(0.68 * img.shape[1])]


def test_the_replay_console_renders_and_its_timeline_moves_the_robots(browser, replay, artifacts):
    pg = browser.new_page(viewport=VIEWPORT)
    try:
        pg.goto(replay)
        pg.wait_for_selector("canvas", timeout=30_000)
        pg.get_by_text("time (s)").first.wait_for(timeout=30_000)
        _settle(pg)
        start = _scene_part(pg.screenshot(path=str(artifacts / "replay_start.png"), timeout=60_000))
        assert start.std() > 12.0, "the 3D view looks blank"
        body = pg.inner_text("body")
        for label in ("Replay", "moves.mcap", "Play", "speed", "Plots"):
            assert label in body
        # drag the timeline slider to its right end with the mouse
        slider = pg.get_by_role("slider").first
        box = slider.bounding_box()
        track = slider.locator("xpath=..").bounding_box()
        pg.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        pg.mouse.down()
        pg.mouse.move(track["x"] + track["width"] - 1, box["y"] + box["height"] / 2, steps=12)
        pg.mouse.up()
        assert wait_for(lambda: float(slider.get_attribute("aria-valuenow")) > 0.9, timeout=10.0)
        time.sleep(3.0)  # the robots redraw at 20 Hz; software WebGL is slow
        _settle(pg, min_s=1.0)
        end = _scene_part(pg.screenshot(path=str(artifacts / "replay_end.png"), timeout=60_000))
        changed = np.abs(end - start).max(axis=2) > 40
        assert changed.mean() > 0.001, "the robots did not move in the view"
        # Play from the start runs the timeline forward
        pg.mouse.move(box["x"] + 2, box["y"] + box["height"] / 2)
        pg.mouse.down()
        pg.mouse.move(track["x"] + 1, box["y"] + box["height"] / 2, steps=8)
        pg.mouse.up()
        assert wait_for(lambda: float(slider.get_attribute("aria-valuenow")) < 0.2, timeout=10.0)
        pg.get_by_text("Play", exact=True).first.click()
        assert wait_for(lambda: float(slider.get_attribute("aria-valuenow")) > 0.3, timeout=15.0)
    finally:
        pg.close()
