"""The console in a real browser: Debian's chromium (headless, software WebGL) via Playwright,
opened at the session's console_url, through the API's one port (page and websocket relayed).

The page loads, the 3D canvas is not blank, the panel shows the beta slider and a
toggle per constraint, and dragging the left master gizmo's x arrow with the mouse
moves the master handle and then the tool. The screenshot is kept in
test-artifacts/console.png.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.console.masters import GIZMO_SCALE
from tests.polling import wait_for

VIEWPORT = {"width": 1200, "height": 760}


@pytest.fixture(scope="module")
def served(one_port):
    c, loop, console_url, _ = one_port
    return c, loop


@pytest.fixture(scope="module")
def page(browser, one_port):
    c, _, console_url, _ = one_port
    assert f":{c.port}/" not in console_url  # not the console's own server
    pg = browser.new_page(viewport=VIEWPORT)
    pg.goto(console_url)
    pg.wait_for_selector("canvas", timeout=30_000)
    pg.get_by_text("beta", exact=True).first.wait_for(timeout=30_000)
    assert wait_for(lambda: len(c.server.get_clients()) >= 1, timeout=10.0)
    _settle(pg)
    yield pg
    pg.close()


FRAME_MS = "() => new Promise(r => { let n = 0; const t0 = performance.now(); " \
           "function f() { if (++n == 4) r((performance.now() - t0) / 4); else requestAnimationFrame(f); } " \
           "requestAnimationFrame(f); })"


def _settle(pg, min_s: float = 5.0, max_s: float = 45.0) -> None:
    """Software WebGL stalls for seconds once, compiling shaders after the meshes arrive:
    wait until some seconds have passed and frames come at a few per second."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < max_s:
        ms = pg.evaluate(FRAME_MS)
        if time.monotonic() - t0 >= min_s and ms < 500.0:
            return


def _rgb(png: bytes) -> np.ndarray:
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def test_page_shows_the_scene_and_the_control_panel(page, served, artifacts):
    c, _ = served
    time.sleep(1.0)  # a few more frames
    png = page.screenshot(path=str(artifacts / "console.png"), timeout=60_000)
    img = _rgb(png)
    scene_part = img[:, : int(0.68 * img.shape[1])]  # left of the panel: the 3D view
    assert scene_part.std() > 12.0, "the 3D view looks blank"
    # more than a few colours: robots, board, gizmo
    assert len(np.unique((scene_part // 32).reshape(-1, 3), axis=0)) > 8
    body = page.inner_text("body")
    assert "beta" in body
    for cid in ("shaft_shaft", "left_tip_board", "right_tip_board", "left_joint_limits", "right_joint_limits"):
        assert cid in body, f"no toggle for constraint {cid}"
    for label in ("alpha", "motion scale", "QP solver", "Hold to clutch left", "Reset", "Pause"):
        assert label in body
    assert "control" in body and "Hz" in body  # the status line


def _project(cam, p: np.ndarray) -> tuple[float, float]:
    """Pixel of world point p in a viser client's camera (OpenCV convention: x right, y down, z ahead)."""
    from controller.dq import rotation_matrix

    R = rotation_matrix(np.asarray(cam.wxyz, float))
    x, y, z = R.T @ (np.asarray(p, float) - np.asarray(cam.position, float))
    f = 0.5 * VIEWPORT["height"] / np.tan(0.5 * cam.fov)
    return 0.5 * VIEWPORT["width"] + f * x / z, 0.5 * VIEWPORT["height"] + f * y / z


def test_dragging_the_gizmo_with_the_mouse_moves_the_master_and_the_tool(page, served, artifacts):
    c, rt = served
    client = next(iter(c.server.get_clients().values()))
    cam = client.camera
    p0 = np.array(rt.snapshot().master("left").position)
    tip0 = np.array(rt.snapshot().robot("psm_left").tip.position)
    # grab the x arrow near its head and pull it along its own screen direction
    ax0 = np.array(_project(cam, p0 + [0.55 * GIZMO_SCALE, 0.0, 0.0]))
    ax1 = np.array(_project(cam, p0 + [0.95 * GIZMO_SCALE, 0.0, 0.0]))
    grab = np.array(_project(cam, p0 + [0.85 * GIZMO_SCALE, 0.0, 0.0]))
    direction = (ax1 - ax0) / np.linalg.norm(ax1 - ax0)
    page.mouse.move(*grab)
    page.mouse.down()
    for k in range(1, 6):  # each move waits for a (slow, software-rendered) frame
        page.mouse.move(*(grab - direction * 12.0 * k))  # toward -x: away from the other arm
    page.mouse.up()
    moved = wait_for(lambda: np.array(rt.snapshot().master("left").position)[0] < p0[0] - 0.003, timeout=5.0)
    page.screenshot(path=str(artifacts / "console_after_drag.png"), timeout=60_000)
    assert moved, "the mouse drag did not move the master handle"
    p1 = np.array(rt.snapshot().master("left").position)
    assert abs(p1[1] - p0[1]) < 1e-3 and abs(p1[2] - p0[2]) < 1e-3  # along the x arrow only

    def tip_x():
        return rt.snapshot().robot("psm_left").tip.position[0]

    assert wait_for(lambda: abs(tip_x() - (tip0[0] + 0.5 * (p1[0] - p0[0]))) < 1e-3, timeout=5.0)
