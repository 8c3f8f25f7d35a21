"""The renderer's endoscope image against the console's own view of the same state, in Chromium.

The console (through the API's one port) is put in its endoscope view: chromium's camera at the
scene camera's pose with its vertical field of view, in a viewport of the camera's resolution (so
the same aspect; the canvas fills it). What the renderer does not draw is hidden in the browser
(the GUI panel, notifications, constraint shapes, master handles, floor, axes; not the lights), and the robots are
painted one colour (magenta) in both pictures, so that their silhouettes are the magenta pixels.
The robots hold still (no master moves), so the screenshot and ``Renderer.render`` see one state:
their silhouettes overlap at >= 90 % IoU.

Tips: each tip projected with ``CameraInfo`` (K and the camera pose) is compared with where the
tip is found in the pictures: in the rendered image by a ``marks=`` ball of its own colour drawn
over everything (its pixels' centroid), and in the browser by an unlit round point of that colour
(viser's point cloud of one point) at the tip, with the robots hidden (its pixels' centroid; a lit
ball's centroid leans to its lit side by 2 px). Both within 2 px (measured: under 0.3 px).

PNGs in test-artifacts/: render_vs_console_{browser,render,masks,tips_render,tips_browser}.png
(masks: red the browser's, green the renderer's, yellow both).
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from tests.browser.test_console_browser import _rgb, _settle
from tests.polling import wait_for

MAGENTA = (255, 0, 255)
TIP_COLORS = ((0, 255, 0), (0, 255, 255))  # per robot
TIP_RADIUS = 0.0015  # m: about 4 px at the tips' depth
HIDE_DOM = ".mantine-Paper-root, .mantine-Notifications-root, a { display: none !important; }"
SHOWN = ("robots", "tools", "world")  # the console's nodes the renderer draws too (under the session's root)


def _magenta(img: np.ndarray) -> np.ndarray:
    """Pixels whose colour is lit magenta (red and blue alike, no green)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 40) & (b > 40) & (g < 0.3 * np.minimum(r, b)) & (np.abs(r - b) < 0.35 * np.maximum(r, b))


def _of_color(img: np.ndarray, rgb) -> np.ndarray:
    """Pixels of a lit shade of ``rgb`` (its zero channels near zero, its others bright)."""
    rgb = np.asarray(rgb, float)
    on, off = img[..., rgb > 0], img[..., rgb == 0]
    return (on.min(axis=-1) > 40) & (off.max(axis=-1, initial=0.0) < 0.5 * on.min(axis=-1))


def _paint_robots(renderer) -> None:
    """Every robot part of the renderer (links, tool, tip) in magenta (its drawables' colour)."""
    for d in renderer._parts:
        if d.owner is not None and isinstance(d.owner[0], int):
            d.color = tuple(c / 255.0 for c in MAGENTA) + (1.0,)


def _in_viser(c, fn) -> None:
    c._in_viser_loop(fn)  # scene changes from the viser loop's thread, as the console's own frames


def _show_only(c, prefixes) -> None:
    """Hide every scene node of the console but those under ``prefixes`` (and their ancestors)."""
    keep = (*prefixes, "/stage")  # and the lights

    def run():
        for name, h in list(c.server.scene._handle_from_node_name.items()):
            h.visible = any(name.startswith(k) or k.startswith(name + "/") for k in keep)
    _in_viser(c, run)


def _save(path, img) -> None:
    Image.fromarray(np.asarray(img, np.uint8)).save(path)


def _centroid(mask: np.ndarray) -> np.ndarray:
    v, u = np.nonzero(mask)
    assert u.size > 0, "the tip mark is not in the image"
    return np.array([u.mean(), v.mean()])


@pytest.fixture(scope="module")
def scoped(browser, one_port):
    """A page of the console's endoscope view at the camera's resolution, robots in magenta."""
    c, loop, console_url, _ = one_port
    w, h = loop.rig.scene.camera.resolution
    page = browser.new_page(viewport={"width": int(w), "height": int(h)})
    try:
        page.goto(console_url)
        page.wait_for_selector("canvas", timeout=60_000)
        page.get_by_text("Endoscope view", exact=True).wait_for(timeout=60_000)
        assert wait_for(lambda: len(c.server.get_clients()) >= 1, timeout=10.0)
        page.add_style_tag(content=HIDE_DOM)
        assert page.evaluate("(() => { const r = document.querySelector('canvas').getBoundingClientRect();"
                             " return [r.x, r.y, r.width, r.height]; })()") == [0, 0, w, h]
        root = c._root
        _show_only(c, [f"{root}/{k}" for k in SHOWN])

        def paint():
            for rv in c.robots:
                for m in rv.meshes:
                    m.color = MAGENTA
        _in_viser(c, paint)
        c.set_endoscope(True)
        client = next(iter(c.server.get_clients().values()))
        cam = loop.snapshot().camera
        assert wait_for(lambda: np.allclose(client.camera.position, cam.position, atol=1e-6), timeout=10.0)
        assert abs(client.camera.fov - cam.fov) < 1e-9
        _settle(page, min_s=3.0, max_s=60.0)
        yield c, loop, page
    finally:
        page.close()


def test_the_tools_silhouettes_match_the_consoles_view(scoped, artifacts):
    from app.render.renderer import Renderer

    c, loop, page = scoped
    before = loop.snapshot()
    shot = _rgb(page.screenshot(path=str(artifacts / "render_vs_console_browser.png"), timeout=90_000))
    snap = loop.snapshot()
    for a, b in zip(before.robots, snap.robots):
        assert np.allclose(a.q, b.q, atol=1e-9), "the robots moved during the screenshot"
    r = Renderer(loop.rig)
    try:
        _paint_robots(r)
        image = r.render(snap)[0]
    finally:
        r.close()
    _save(artifacts / "render_vs_console_render.png", image)
    seen, drawn = _magenta(shot), _magenta(image.astype(float))
    _save(artifacts / "render_vs_console_masks.png", np.stack([seen, drawn, np.zeros_like(seen)], -1) * 255)
    assert drawn.sum() > 2000 and seen.sum() > 2000, (drawn.sum(), seen.sum())  # the tools are in view
    iou = (seen & drawn).sum() / (seen | drawn).sum()
    print(f"silhouette IoU {iou:.4f}: {seen.sum()} browser px, {drawn.sum()} rendered px")
    assert iou >= 0.90


def test_projected_tips_land_on_the_tips_in_both_images(scoped, artifacts):
    from app.render.renderer import Renderer

    c, loop, page = scoped
    snap = loop.snapshot()
    r = Renderer(loop.rig)
    try:
        info, eye = r.camera_info()[0], r.eye_poses(snap)[0]
        marks = [(rs.tip.position, TIP_RADIUS, col) for rs, col in zip(snap.robots, TIP_COLORS)]
        image = r.render(snap, marks=marks)[0].astype(float)
    finally:
        r.close()
    view = np.linalg.inv(eye)
    projected = [np.array(info.pixel((view @ np.append(rs.tip.position, 1.0))[:3])) for rs in snap.robots]

    root = c._root

    def add_tips():
        for i, (rs, col) in enumerate(zip(snap.robots, TIP_COLORS)):
            c.server.scene.add_point_cloud(f"{root}/test_tips/{i}", np.array([rs.tip.position], np.float32),
                                           np.array([col], np.uint8), point_size=2 * TIP_RADIUS,
                                           point_shape="circle")
    _in_viser(c, add_tips)
    _show_only(c, [f"{root}/test_tips"])
    _settle(page, min_s=3.0, max_s=60.0)
    shot = _rgb(page.screenshot(timeout=90_000))
    marked = shot.copy()
    for (u, v) in projected:
        marked[int(round(v)), int(round(u))] = (255, 0, 0)
    _save(artifacts / "render_vs_console_tips_browser.png", marked)
    _save(artifacts / "render_vs_console_tips_render.png", image)
    for i, (uv, col) in enumerate(zip(projected, TIP_COLORS)):
        in_render = _centroid(np.all(image == np.asarray(col, float), axis=-1))
        in_browser = _centroid(_of_color(shot, col))
        print(f"tip {i}: projected {uv.round(2)}, rendered {in_render.round(2)}, browser {in_browser.round(2)}")
        assert np.linalg.norm(in_render - uv) <= 2.0
        assert np.linalg.norm(in_browser - uv) <= 2.0


def test_the_consoles_image_panel_shows_the_rendered_view(browser, one_port, artifacts):
    """The panel's <img> (the console's ``camera_panel``) is the renderer's image of the state, as
    the browser scales it to the panel: within 20 dB PSNR of the rendered image resized likewise."""
    from app.console.camera_panel import DOWNSAMPLE
    from app.render.renderer import Renderer
    from tests.browser.test_console_browser import VIEWPORT

    c, loop, console_url, _ = one_port
    page = browser.new_page(viewport=VIEWPORT)
    try:
        page.goto(console_url)
        page.wait_for_selector("canvas", timeout=60_000)
        width = loop.rig.scene.camera.resolution[0] // DOWNSAMPLE
        find = ("(() => { const i = [...document.images].find(i => i.naturalWidth === %d); if (!i) return null;"
                " i.scrollIntoView(); const r = i.getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })()"
                % width)
        assert wait_for(lambda: page.evaluate(find), timeout=120.0, period=0.5), "no image of the panel's width"
        assert "Endoscope image\n\nShow image" in page.inner_text("body")
        n = c.camera_panel.images
        assert wait_for(lambda: c.camera_panel.images > n + 2, timeout=60.0)
        _settle(page, min_s=2.0, max_s=60.0)
        x, y, bw, bh = page.evaluate(find)
        shown = _rgb(page.screenshot(clip={"x": x, "y": y, "width": bw, "height": bh}, timeout=90_000))
        page.screenshot(path=str(artifacts / "console_image_panel.png"), timeout=90_000)
    finally:
        page.close()
    r = Renderer(loop.rig)
    try:
        image = r.render(loop.snapshot())[0]
    finally:
        r.close()
    h, w = shown.shape[:2]
    want = np.asarray(Image.fromarray(image).resize((w, h), Image.BILINEAR), float)
    psnr = 10 * np.log10(255.0 ** 2 / np.mean((shown - want) ** 2))
    print(f"panel image {w} x {h} px, PSNR {psnr:.1f} dB against the rendered image")
    assert w > 200 and psnr >= 20.0
