"""The console's teleoperation, in-process: the jaw drawn from its command, operator
presence from the panel and from the key P (the browser's command message), align, locks,
the registration frame turning a handle's frame node, the endoscope view on a connected
client's camera and the frustum, and the gamepad page's link."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.console import Console
from app.runtime import ThreadLoop
from app.sim.session import Session
from app.tools.bench_serve import ViserWsClient
from controller.dq import rotate
from tests.polling import wait_for

SCENE = "dvrk_peg_transfer"


@pytest.fixture(scope="module")
def served():
    rt = ThreadLoop(Session.from_id(SCENE)).start()
    c = Console(rt, port=0, device_link=lambda name: f"../../device/s1/{name}?token=tok")
    yield c, rt
    c.stop()
    rt.stop()


def browser_tab(c: Console, position=(0.3, -0.4, 0.3), fov=0.8) -> ViserWsClient:
    """A websocket client that, like a browser tab, tells its camera first (viser counts a client
    as connected from then on)."""
    n = len(c.server.get_clients())
    ws = ViserWsClient(c.url)
    ws.send("ViewerCameraMessage", wxyz=[1.0, 0.0, 0.0, 0.0], position=list(position), fov=fov, near=0.01, far=100.0,
            image_height=600, image_width=800, look_at=[0.0, 0.0, 0.0], up_direction=[0.0, 0.0, 1.0])
    assert wait_for(lambda: len(c.server.get_clients()) > n)
    return ws


@pytest.fixture
def console(served):
    c, rt = served
    c.reset()
    wait_for(lambda: rt.snapshot().time > 0.05)
    yield c, rt


def test_the_jaw_slider_commands_the_jaw_and_the_console_draws_it(console):
    c, rt = console
    rv = c.robots[0]
    closed = rv.world["jaw_1_link"].copy()
    c.panel.teleop.masters["left"]["jaw"].value = 1.0
    assert rt.snapshot().master("left").jaw_command == 1.0
    assert wait_for(lambda: rt.snapshot().master("left").jaw == 1.0, timeout=3.0)
    q = np.array(rt.snapshot().robot("psm_left").q)
    ref = rv.forward(rv.robot.display_vector(q, {"jaw": 1.0}))  # the general path, at the jaw's value
    assert wait_for(lambda: np.allclose(rv.world["jaw_1_link"], ref["jaw_1_link"], atol=1e-9), timeout=3.0)
    # each jaw turned half the opening (mimic +-1/2): 0.5 rad from where it was closed
    R0, R1 = closed[:3, :3], rv.world["jaw_1_link"][:3, :3]
    assert math.acos((np.trace(R0.T @ R1) - 1.0) / 2.0) == pytest.approx(0.5, abs=1e-3)


def test_operator_presence_from_the_panel_and_from_the_key(console):
    c, rt = console
    c.panel.teleop.present.value = False
    assert rt.snapshot().operator_present is False
    assert {m.state for m in rt.snapshot().masters} == {"disabled"}
    ws = browser_tab(c)
    try:
        assert wait_for(lambda: "RegisterCommandMessage" in ws.types)
        ws.send("CommandTriggerMessage", uuid=c.panel.teleop.key._impl.uuid)  # what pressing P sends
        assert wait_for(lambda: rt.snapshot().operator_present is True)
        assert wait_for(lambda: c.panel.teleop.present.value is True, timeout=3.0)  # the checkbox follows
    finally:
        ws.close()
    assert c.admit(b"\x82\xa4type\xb5CommandTriggerMessage\xa4uuid\xa1x") == (True, None)


def test_align_turns_the_handle_to_the_tool_and_an_absolute_master_follows(console):
    c, rt = console
    c.panel.teleop.masters["left"]["alignment"].value = "absolute"
    rt.set_clutch("left", True)
    rt.set_clutch("left", False)
    assert rt.snapshot().master("left").state == "aligning"
    tip0 = np.array(rt.snapshot().robot("psm_left").tip.position)
    c.align("left")
    assert wait_for(lambda: rt.snapshot().master("left").state == "following")
    assert rt.snapshot().master("left").alignment_error < 1e-6
    assert np.allclose(c.gizmos["left"].wxyz, rt.snapshot().master("left").align_wxyz, atol=1e-9)
    assert np.linalg.norm(np.array(rt.snapshot().robot("psm_left").tip.position) - tip0) < 1e-4  # no jump


def test_lock_checkboxes_lock_the_master(console):
    c, rt = console
    c.panel.teleop.masters["right"]["translation"].value = True
    c.panel.teleop.masters["right"]["rotation"].value = True
    m = rt.snapshot().master("right")
    assert m.translation_locked and m.rotation_locked
    c.panel.teleop.masters["right"]["translation"].value = False
    assert not rt.snapshot().master("right").translation_locked


def test_camera_registration_turns_the_handle_frame_about_the_handle(console):
    c, rt = console
    world_before = c.handles.world_position("left", rt.snapshot().master("left").position)
    c.panel.teleop.masters["left"]["registration"].value = "camera"
    cam = rt.snapshot().camera
    assert rt.snapshot().master("left").registration == "camera"
    frame = c.handles.frames["left"]
    assert wait_for(lambda: np.allclose(frame.wxyz, cam.wxyz, atol=1e-9), timeout=3.0)
    p = np.asarray(rt.snapshot().master("left").position)
    np.testing.assert_allclose(np.asarray(frame.position) + rotate(np.asarray(frame.wxyz), p), world_before,
                               atol=1e-9)  # the handle stays where it was in the world
    c.panel.teleop.masters["left"]["registration"].value = "world"
    assert wait_for(lambda: np.allclose(frame.wxyz, [1, 0, 0, 0], atol=1e-9), timeout=3.0)


def test_the_endoscope_view_moves_a_browsers_camera_and_gives_it_back(console):
    c, rt = console
    before = set(c.server.get_clients())
    ws = browser_tab(c)
    try:
        client = next(cl for k, cl in c.server.get_clients().items() if k not in before)
        assert np.allclose(client.camera.position, [0.3, -0.4, 0.3])
        c.panel.teleop.endoscope.value = True
        cam = rt.snapshot().camera
        assert np.allclose(client.camera.position, cam.position) and client.camera.fov == cam.fov
        look = np.asarray(client.camera.look_at) - np.asarray(cam.position)
        R = np.array([rotate(np.asarray(cam.wxyz), e) for e in np.eye(3)]).T
        np.testing.assert_allclose(look / np.linalg.norm(look), R[:, 2], atol=1e-9)  # along the view direction
        assert c.endoscope.frustum.visible is False
        assert wait_for(lambda: "SetCameraFovMessage" in ws.types)  # the browser was told
        c.panel.teleop.endoscope.value = False
        assert np.allclose(client.camera.position, [0.3, -0.4, 0.3]) and client.camera.fov == 0.8
        assert c.endoscope.frustum.visible is True
    finally:
        ws.close()


def test_the_panel_links_each_masters_gamepad_page(served):
    c, _ = served
    for name in ("left", "right"):
        assert f'href="../../device/s1/{name}?token=tok"' in c.panel.teleop.masters[name]["device"].content
    watch = Console(c.loop, read_only=True, device_link=lambda name: "x")
    try:
        assert "device" not in watch.panel.teleop.masters["left"]  # a watch view links no operator page
    finally:
        watch.stop()
