"""The console's image panel (``app.console.camera_panel``) on a paused dVRK loop: the image it shows
is the renderer's left eye of the loop's snapshot (every 2nd pixel), unticking stops it, a machine
that cannot render gets the reason in the panel, and the console builds the panel for a scene with
a camera."""

from __future__ import annotations

import time

import numpy as np
import pytest
import viser

from app.console.camera_panel import DOWNSAMPLE, CameraPanel
from app.render.gl import RendererUnavailable
from app.runtime import ThreadLoop
from app.sim.session import Session
from tests.polling import wait_for

pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")


@pytest.fixture(scope="module")
def paused():
    rt = ThreadLoop(Session.from_id("dvrk_peg_transfer")).start()
    assert wait_for(lambda: rt.snapshot().time > 0.01, timeout=30.0)
    rt.pause()
    server = viser.ViserServer(port=0, verbose=False)
    yield rt, server
    server.stop()
    rt.stop()


def _panel(rt, server, clients=1):
    return CameraPanel(server.gui, rt, lambda: clients, lambda fn: fn())


def test_the_panel_shows_the_rendered_view_of_the_latest_snapshot(paused):
    from app.render.renderer import Renderer

    rt, server = paused
    p = _panel(rt, server)
    try:
        assert wait_for(lambda: p.images >= 2, timeout=60.0)
        r = Renderer(rt.rig)
        try:
            want = r.render(rt.snapshot())[0][::DOWNSAMPLE, ::DOWNSAMPLE]
        finally:
            r.close()
        assert p.image.image.shape == (240, 320, 3)
        assert np.array_equal(p.image.image, want)
        assert np.ptp(want) > 50  # not a blank image
    finally:
        p.remove()


def test_unticking_stops_the_images_and_no_browser_renders_none(paused):
    rt, server = paused
    p = _panel(rt, server)
    try:
        assert wait_for(lambda: p.images >= 1, timeout=60.0)
        p.show.value = False
        time.sleep(0.5)  # an image being rendered when unticked still arrives
        n = p.images
        assert not wait_for(lambda: p.images > n, timeout=1.5)
        p.show.value = True
        assert wait_for(lambda: p.images > n, timeout=30.0)
    finally:
        p.remove()
    idle = _panel(rt, server, clients=0)
    try:
        assert not wait_for(lambda: idle.images > 0, timeout=1.0)
    finally:
        idle.remove()


def test_a_machine_that_cannot_render_says_why_in_the_panel(paused, monkeypatch):
    import app.render.renderer as renderer

    def unavailable(*_a, **_k):
        raise RendererUnavailable("no EGL library: apt-get install libegl1 libegl-mesa0")

    monkeypatch.setattr(renderer, "Renderer", unavailable)
    rt, server = paused
    p = _panel(rt, server)
    try:
        assert wait_for(lambda: p.status.visible, timeout=10.0)
        assert p.status.content == "no images: no EGL library: apt-get install libegl1 libegl-mesa0"
        assert not p.image.visible and p.images == 0
        assert wait_for(lambda: not p._thread.is_alive(), timeout=5.0)  # no retries in a loop
    finally:
        p.remove()


def test_the_console_has_the_panel_where_the_scene_has_a_camera(paused):
    from app.console import Console

    rt, _ = paused
    c = Console(rt, port=0)
    try:
        assert isinstance(c.camera_panel, CameraPanel) and c.camera_panel.show.value
        assert c.camera_panel.folder.label == "Endoscope image"
    finally:
        c.stop()
    assert not c.camera_panel._thread.is_alive()


def test_a_failed_image_is_said_once_and_the_panel_comes_back(paused, monkeypatch):
    rt, server = paused
    p = _panel(rt, server)
    try:
        assert wait_for(lambda: p.images >= 1, timeout=60.0)
        real = rt.snapshot

        def down():
            raise RuntimeError("the control loop is restarting")
        monkeypatch.setattr(rt, "snapshot", down)
        assert wait_for(lambda: p.status.visible, timeout=10.0)
        assert p.status.content == "no image now: RuntimeError: the control loop is restarting"
        assert not p.image.visible and p._thread.is_alive()
        n = p.images
        monkeypatch.setattr(rt, "snapshot", real)
        assert wait_for(lambda: p.images > n, timeout=30.0)
        assert p.image.visible and not p.status.visible
    finally:
        p.remove()
