"""The console over viser's websocket protocol, with clients that behave like browser tabs.

A client connects with subprotocol ``viser-v<viser.__version__>``, reads and decodes
everything the server sends (zstd + msgpack frames), and drags a master gizmo with
the messages a browser sends: TransformControlsDragStartMessage, ...UpdateMessage
(name, wxyz, position) at 20 Hz, ...DragEndMessage.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from app.tools.bench_serve import ViserWsClient
from tests.polling import wait_for


class Recorder:
    """Collects the SetPosition messages a client receives, by node name."""

    def __init__(self):
        self.lock = threading.Lock()
        self.positions: dict[str, list] = {}
        self.types: set[str] = set()

    def __call__(self, m: dict) -> None:
        with self.lock:
            self.types.add(m["type"])
            if m["type"] == "SetPositionMessage":
                self.positions.setdefault(m["name"], []).append(m["position"])


def test_gizmo_drag_messages_from_a_websocket_client_move_the_robot_and_every_tab_sees_it(served):
    c, rt = served
    c.reset()
    rec_a, rec_b = Recorder(), Recorder()
    a = ViserWsClient(c.url, on_message=rec_a)
    b = ViserWsClient(c.url, on_message=rec_b)  # a second tab, watching
    try:
        assert wait_for(lambda: "TransformControlsMessage" in a.types and "TransformControlsMessage" in b.types)
        gizmo = c.gizmos["right"].name
        snap = rt.snapshot()
        p0, tip0 = np.array(snap.master("right").position), np.array(snap.robot("psm_right").tip.position)
        target = p0 + [0.02, 0.0, 0.01]  # away from the other arm and up
        a.drag(gizmo, p0, phase="start")
        for k in range(1, 11):  # 0.5 s of drag at the browser's 20 Hz
            a.drag(gizmo, p0 + (target - p0) * k / 10)
            time.sleep(0.05)
        a.drag(gizmo, target, phase="end")

        def tip():
            return np.array(rt.snapshot().robot("psm_right").tip.position)

        assert wait_for(lambda: np.linalg.norm(tip() - (tip0 + 0.5 * (target - p0))) < 1e-3, timeout=5.0)
        np.testing.assert_allclose(rt.snapshot().master("right").position, target)
        np.testing.assert_allclose(c.gizmos["right"].position, target, atol=1e-12)
        # both tabs received the robot's links moving (the right arm's nodes)
        link_prefix = f"{c._root}/robots/psm_right/"
        for rec in (rec_a, rec_b):
            assert wait_for(lambda rec=rec: any(n.startswith(link_prefix) for n in list(rec.positions)))
        # the watching tab also saw the gizmo pose the dragging tab set (viser syncs it)
        assert wait_for(lambda: gizmo in rec_b.positions
                        and np.allclose(rec_b.positions[gizmo][-1], target, atol=1e-9))
    finally:
        a.close()
        b.close()


def test_a_client_that_sends_a_non_finite_pose_does_not_break_the_console(served):
    c, rt = served
    c.reset()
    a = ViserWsClient(c.url)
    try:
        gizmo = c.gizmos["left"].name
        p0 = np.array(rt.snapshot().masters[0].position)
        a.drag(gizmo, p0, phase="start")
        a.drag(gizmo, [float("nan"), 0.0, 0.0])
        a.drag(gizmo, p0, phase="end")
        assert wait_for(lambda: c.panel._error is not None and "finite" in c.panel._error[0])
        assert np.all(np.isfinite(rt.snapshot().master("left").position))
        t = rt.snapshot().time
        assert wait_for(lambda: rt.snapshot().time > t)  # still stepping
    finally:
        a.close()


def test_the_banner_shows_while_the_control_loop_is_down_and_after_it_restarted():
    """A console on a supervised control process killed for real: every tab receives a red
    banner while the loop has failed, an amber one for a while after it restarted."""
    import os
    import signal

    from app.console import Console
    from app.runtime import ProcessLoop
    from app.sim.scene import load_scene

    loop = ProcessLoop(load_scene("dvrk_peg_transfer")).start()
    c = Console(loop, port=0)
    seen: list[str] = []

    def on_message(m):
        content = m.get("updates", {}).get("content") if m["type"] == "GuiUpdateMessage" else None
        if content and "Control loop" in content:
            seen.append(content)

    tab = ViserWsClient(c.url, on_message=on_message)
    try:
        banner = c.panel.banner
        assert not banner.visible
        for n in range(3):
            os.kill(loop.control().pid, signal.SIGKILL)
            assert wait_for(lambda n=n: loop.control().restarts > n or loop.control().state == "failed", timeout=10.0)
        assert wait_for(lambda: loop.control().state == "failed", timeout=5.0)
        assert wait_for(lambda: banner.visible and "Control loop failed" in banner.content, timeout=5.0)
        assert "SIGKILL" in banner.content and "Reset starts it again" in banner.content and "#c0392b" in banner.content
        assert wait_for(lambda: any("Control loop failed" in s for s in seen), timeout=5.0)  # the tab got it
        c.reset()  # the panel's Reset button
        assert loop.control().state == "running"
        assert wait_for(lambda: "Control loop restarted" in banner.content and banner.visible, timeout=5.0)
        assert "#d68910" in banner.content
        assert wait_for(lambda: any("Control loop restarted" in s for s in seen), timeout=5.0)
    finally:
        tab.close()
        c.stop()
        loop.stop()


def test_frames_run_in_viser_s_event_loop_thread_and_keep_coming_while_tabs_come_and_go(served, caplog):
    """Viser wakes each tab's sender with an asyncio.Event that is safe only in its loop's
    thread; a frame queued from the render thread raced the senders of many tabs (RuntimeError:
    deque mutated during iteration, one frame lost and an error on the panel; seen about once a
    minute with 20 tabs, too rare to provoke here). Frames run in viser's loop thread, and keep
    coming while tabs come and go."""
    c, rt = served
    c.reset()
    threads = []
    c._in_viser_loop(lambda: threads.append(threading.get_ident()))
    loop_thread = []
    c.server.get_event_loop().call_soon_threadsafe(lambda: loop_thread.append(threading.get_ident()))
    assert wait_for(lambda: loop_thread) and threads == loop_thread
    frames0 = c.frames
    with caplog.at_level("ERROR", logger="vfi_teleop.console"):
        tabs = [ViserWsClient(c.url) for _ in range(12)]
        try:
            end = time.monotonic() + 4.0
            k = 0
            while time.monotonic() < end:  # tabs leave and arrive while the robots move
                tabs[k % len(tabs)].close()
                tabs[k % len(tabs)] = ViserWsClient(c.url)
                m = rt.snapshot().master("right")
                c.drive_master("right", np.array(m.position) + [0.0, 0.0, 1e-4], np.array(m.wxyz))
                k += 1
                time.sleep(0.05)
        finally:
            for t in tabs:
                t.close()
    assert c.frames - frames0 > 40  # frames kept coming (40 Hz for 4 s, with margin for a loaded machine)
    assert not [r for r in caplog.records if "render frame failed" in r.getMessage()]
