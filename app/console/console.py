"""The browser console: a viser server showing one control loop, with master gizmos.

    c = Console(loop, host="127.0.0.1", port=0)   # serves http://127.0.0.1:<port>/
    c.drive_master("left", position, wxyz)        # what a gizmo drag calls

A gizmo's ``on_update`` sends the master pose to the control loop (``set_master_pose``: a
command applied before the next control period); the loop steps and publishes snapshots;
this module's render thread reads ``loop.snapshot()`` at ``RENDER_HZ`` and sends only what
changed, inside ``server.atomic()``. GUI widgets send commands likewise (``panel``). Every
viser client sees the same scene and panel.

Shown per frame (see ``world`` for geometry and colours): the robots with their jaws, the
master handles in their registration frames with the force Gamma of eq. (7) as an arrow
(``masters``), the tracking error as a line tool tip -> desired position with a label in mm, a
faint ghost of the desired tool pose, and the scene's camera (``endoscope``: its frustum, or
the browsers' view through it; its rendered image in the panel, ``camera_panel``).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import io
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from ..runtime import ControlLoop, LoopUnavailable
from ..sim.errors import InputError
from ..sim.snapshot import Snapshot
from .camera_panel import CameraPanel
from .editing import ShapeGizmos
from .endoscope import Endoscope
from .gate import Gate
from .masters import MasterHandles
from .panel import Panel, PanelActions
from .plots import Plots
from .recording import RecordControls, TimelineControls
from .remote_panel import RemotePanel
from .robot import RobotVisual, ToolVisual, set_pose
from .stage import add_floor, set_stage
from .world import ConstraintVisuals, WorldVisual

log = logging.getLogger("vfi_teleop.console")

RENDER_HZ = 40.0
ROBOT_HZ = 20.0  # robot meshes: ~20 pose messages per arm and update, the bulk of a frame's cost
WATCH_RENDER_HZ = 20.0  # a watch view (many tabs, each frame encoded per tab) at a lower rate
WATCH_ROBOT_HZ = 10.0
STATUS_HZ = 2.0
CONTROL_HZ = 10.0  # how often the banner checks the control loop
FRAME_TIMEOUT = 1.0  # s a frame may wait for viser's event loop
ERROR_MIN_MM = 0.3  # smaller tracking errors hide their line and label
DRIVE_HOLD_S = 0.5  # a gizmo driven less than this ago is not moved to the snapshot's master pose
ERROR_COLOR = (200, 30, 160)
GHOST_COLOR = (120, 200, 120)


class Console:
    """A viser server showing ``loop``; see the module docstring.

    ``on_switch_scene(scene_id)`` (from the registry) starts the loop of another scene, which
    the console then shows; without it the scene menu is disabled. The server listens on
    ``host`` (the registry passes 127.0.0.1: browsers reach it through the web server's relay,
    which asks ``admit`` about every message a browser sends). A watch view (``read_only``)
    renders at ``WATCH_RENDER_HZ``. ``recordings`` (the registry's ``SessionRecordings``) adds
    Record / Stop to an operator console; ``timeline`` (a ``ReplayLoop``, also ``loop``) makes
    it a replay: read only, with the recording's timeline. ``device_link(master)``: the URL of a
    master's gamepad page (relative to the console's page), linked from the panel. ``remote()``: the
    session's remote links (``app.bridge.remote.status.RemoteLinks``) or None, shown by ``remote_panel``.
    """

    def __init__(self, loop: ControlLoop, host: str = "127.0.0.1", port: int = 0, read_only: bool = False,
                 scene_choices: list[str] | None = None,
                 on_switch_scene: Callable[[str], ControlLoop] | None = None, recordings: Any = None,
                 timeline: Any = None, device_link: Callable[[str], str] | None = None,
                 remote: Callable[[], Any] | None = None):
        self.read_only = read_only or timeline is not None
        self.recordings = None if self.read_only else recordings  # the session's (registry.SessionRecordings)
        self.timeline = timeline  # a replay (recording.playback.ReplayLoop, also the loop shown)
        self.device_link = device_link
        self.remote = remote or (lambda: None)
        self.render_hz, self.robot_hz = (WATCH_RENDER_HZ, WATCH_ROBOT_HZ) if self.read_only else (RENDER_HZ, ROBOT_HZ)
        self.gate = Gate(self.read_only)
        self.on_switch_scene = on_switch_scene
        self.scene_choices = list(scene_choices) if scene_choices is not None and on_switch_scene else None
        with contextlib.redirect_stdout(io.StringIO()):  # viser's banner names its loopback port: not for users
            self.server = viser.ViserServer(host=host, port=port, label="vfi-teleop", verbose=False)
        self.server.scene.set_up_direction("+z")
        set_stage(self.server)
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        self.host, self.port = host, self.server.get_port()
        self.frames = 0  # render loop iterations that read a snapshot
        self.frame_times: deque[float] = deque(maxlen=300)  # s of Python per frame
        self._frame_stamps: deque[float] = deque(maxlen=120)
        self._lock = threading.RLock()  # render frame vs attach
        self._gen = 0
        self._built = False
        self.endoscope: Endoscope | None = None
        self.server.on_client_connect(self._connected)
        self.attach(loop)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._render_loop, name="console-render", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ public
    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def client_count(self) -> int:
        return len(self.server.get_clients())

    def admit(self, raw: bytes | str) -> tuple[bool, str | None]:
        """Whether a browser's message may reach viser: (pass it on, reason to close the
        connection or None); see ``gate``."""
        return self.gate.admit(raw)

    def stop(self) -> None:
        """Stop the render thread and the viser server (not the control loop)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)
        if self._built and self.camera_panel is not None:
            self.camera_panel.remove()
        self.server.stop()

    def drive_master(self, name: str, position, wxyz) -> None:
        """Send a master handle's pose (what the gizmo's on_update calls); ignored in a watch view."""
        if self.read_only:
            return
        self._driven[name] = time.monotonic()
        try:
            self.loop.set_master_pose(name, np.asarray(position, float), np.asarray(wxyz, float))
        except (InputError, LoopUnavailable) as exc:
            self._driven.pop(name, None)  # the gizmo goes back to the master's pose
            self.panel.error(str(exc))

    def align(self, name: str) -> None:
        """Turn master ``name``'s handle to its tool's orientation setpoint (in its registration frame), as
        the dVRK's motors turn the MTM: what an absolute alignment waits for."""
        m = self.loop.snapshot().master(name)
        g = self.gizmos[name]
        self.drive_master(name, np.asarray(g.position), np.asarray(m.align_wxyz))
        set_pose(g, wxyz=m.align_wxyz)

    def set_endoscope(self, on: bool) -> None:
        """The endoscope view on (every browser looks through the scene's camera) or off."""
        if self.endoscope is None:
            raise InputError("endoscope: this scene declares no camera")
        with self._lock:
            self.endoscope.set_view(on)

    def _connected(self, client) -> None:
        if self.endoscope is not None and self.endoscope.on:
            self.endoscope.apply(client)

    def attach(self, loop: ControlLoop) -> None:
        """Show ``loop`` (after a scene switch): rebuild robots, constraint shapes, GUI."""
        with self._lock:
            if self._built:
                self._teardown()
            self.loop = loop
            self._gen += 1
            root = self._root = f"/s{self._gen}"
            snap = loop.snapshot()
            scene = self.server.scene
            with self.server.atomic():
                self._root_frame = scene.add_frame(root, show_axes=False)
                self.robots = [RobotVisual(scene, r, f"{root}/robots/{r.name}", np.array(rs.q))
                               for r, rs in zip(loop.rig.robots, snap.robots)]
                add_floor(scene, root, self._camera(loop, snap))
                WorldVisual(scene, loop.scene, f"{root}/world")
                self.cons = ConstraintVisuals(scene, loop.rig, f"{root}/constraints")
                self.cons.update_poses(self.robots, [r.tip.position for r in snap.robots], [True] * len(self.robots))
                self.tools = {i: ToolVisual(scene, f"{root}/tools/{r.name}", spec.tool.radius, r.shaft_length)
                              for i, (r, spec) in enumerate(zip(loop.rig.robots, loop.scene.robots)) if spec.tool}
                self.shape_gizmos = None if self.read_only else ShapeGizmos(
                    scene, loop, snap, f"{root}/shape_gizmos", lambda msg: self.panel.error(msg))
                self.endoscope = None if snap.camera is None else Endoscope(self.server, snap.camera, root)
                actions = PanelActions(self.switch_scene, self.reset, self.notify,
                                       self.shape_gizmos.show if self.shape_gizmos else None,
                                       None if self.read_only else self.align, self.set_endoscope,
                                       None if self.read_only else self.device_link)
                self.panel = Panel(self.server.gui, loop, snap, self.read_only, self.scene_choices, actions)
                self._recording_controls(loop)
                by_name = {r.name: rv for r, rv in zip(loop.rig.robots, self.robots)}
                below_status = 0.5 * (self.panel.status.order + self.panel.scene.order)  # what holds, on top
                self.remote_panel = RemotePanel(self.server, self.remote, by_name, root, self.read_only, below_status,
                                                self.panel.error)
                self.camera_panel = None if snap.camera is None else CameraPanel(
                    self.server.gui, loop, self.client_count, self._in_viser_loop, self.panel.scene.order + 0.5)
                with self.panel.plots_folder:
                    self.plots = Plots(self.server.gui, snap, dict(self.cons.zone), self.render_hz)
                self.handles = MasterHandles(scene, snap, root, self.read_only, self._dragged)
                self.gizmos, self.arrows, self.force_labels = self.handles.gizmos, self.handles.arrows, \
                    self.handles.force_labels
                self._add_tool_marks(scene, snap, root)
            self._driven: dict[str, float] = {}
            self._last_snap: Snapshot | None = None
            self._last_status = self._last_control = 0.0
            self._last_robots = 0.0
            self._robots_behind = False
            self._built = True

    def switch_scene(self, scene_id: str) -> None:
        """What the scene menu calls: the registry starts the other scene's loop, shown here."""
        if scene_id == self.loop.scene.id:
            return
        if self.on_switch_scene is None:
            raise InputError("scene: this console cannot switch scenes (open another scene from the landing page)")
        self.attach(self.on_switch_scene(scene_id))

    def reset(self) -> None:
        """Back to the scene's start; plots start over."""
        self.loop.reset()
        self._driven.clear()
        with self._lock:
            for r in self.plots.rings.values():
                r.clear()

    def notify(self, title: str, body: str, client: Any = None) -> None:
        """A notification on one client (the one that acted) or on all."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for cl in clients:
            try:
                cl.add_notification(title, body, auto_close_seconds=6.0, color="red")
            except Exception:  # noqa: BLE001 - a client that just left
                pass

    def render_stats(self) -> dict:
        """Frames rendered, achieved render rate (Hz) and Python time per frame (ms, median / max)."""
        st = list(self._frame_stamps)
        rate = (len(st) - 1) / (st[-1] - st[0]) if len(st) > 1 and st[-1] > st[0] else 0.0
        ft = sorted(self.frame_times) or [0.0]
        return {"frames": self.frames, "render_hz": rate, "frame_ms_median": 1e3 * ft[len(ft) // 2],
                "frame_ms_max": 1e3 * ft[-1]}

    # ------------------------------------------------------------------ building
    def _camera(self, loop: ControlLoop, snap: Snapshot) -> list[np.ndarray]:
        """Initial view: from the front and above, on the tools' workspace and the master handles;
        the points it frames (and the robots' links, for the floor)."""
        w = loop.scene.world
        work = [np.asarray(r.tip.position) for r in snap.robots]
        if w.board is not None:
            work.append(np.asarray(w.board.center))
        work += [np.asarray(b.center) for b in w.bodies.values()] + [np.asarray(b.center) for b in w.boxes.values()]
        for rv, spec in zip(self.robots, loop.scene.robots):  # a URDF arm with its tool: show all of it
            if spec.tool:
                work += [T[:3, 3] for T in rv.world.values()]
        pts = work + [np.asarray(m.position) for m in snap.masters]
        c = np.mean(work, axis=0)
        span = float(np.max(np.ptp(np.array(pts), axis=0))) if len(pts) > 1 else 0.2
        dist = max(0.2, 1.35 * span)
        view = np.array([0.12, -1.0, 0.62])
        cam = self.server.initial_camera
        c = c + [0.3 * dist, 0.0, 0.0]  # the GUI panel covers the right of the view: look a bit right
        cam.look_at = tuple(c)
        cam.position = tuple(c + dist * view / np.linalg.norm(view))
        cam.up = (0.0, 0.0, 1.0)
        cam.near = 0.005
        return pts + [T[:3, 3] for rv in self.robots for T in rv.world.values()]

    def _dragged(self, name: str, event) -> None:
        g = event.target
        self.drive_master(name, g.position, g.wxyz)

    def _add_tool_marks(self, scene, snap: Snapshot, root: str) -> None:
        driven = {m.robot for m in snap.masters}
        self.marks: dict[str, dict] = {}
        for r in snap.robots:
            if r.name not in driven:
                continue
            n = r.name
            self.marks[n] = {
                "line": scene.add_line_segments(f"{root}/error/{n}", np.array([[r.tip.position, r.desired.position]],
                                                                              np.float32), ERROR_COLOR,
                                                thickness=3.0, thickness_units="screen", visible=False),
                "label": scene.add_label(f"{root}/error/{n}_label", "0.0 mm", position=r.desired.position,
                                         font_screen_scale=0.8, anchor="top-left", visible=False),
                "ghost": scene.add_frame(f"{root}/ghost/{n}", axes_length=0.008, axes_radius=0.0004,
                                         origin_radius=0.0008, position=r.desired.position, wxyz=r.desired.wxyz),
                "sent": None,
            }
            scene.add_icosphere(f"{root}/ghost/{n}/ball", radius=0.0025, color=GHOST_COLOR, opacity=0.3)

    def _recording_controls(self, loop: ControlLoop) -> None:
        """Record / Stop on an operator console with recordings; the timeline of a replay."""
        self.record = self.timeline_controls = None
        if self.recordings is not None:
            self.record = RecordControls(self.server.gui, self.recordings, self.panel.error,
                                         order=self.panel.plots_folder.order - 0.5)  # above the plots
        if self.timeline is not None:
            self.panel.title = f"{loop.scene.title} (replay)"
            self.timeline_controls = TimelineControls(self.server.gui, self.timeline, self.timeline.name)

    def _teardown(self) -> None:
        for c in (self.record, self.timeline_controls):
            if c is not None:
                c.remove()
        if self.camera_panel is not None:
            self.camera_panel.remove()
        self.panel.remove()  # with the plots folder
        self.remote_panel.remove()
        self.handles.remove()
        if self.endoscope is not None:
            self.endoscope.remove()
        if self.shape_gizmos is not None:
            self.shape_gizmos.remove()
        self._root_frame.remove()

    # ------------------------------------------------------------------ rendering
    def _render_loop(self) -> None:
        period = 1.0 / self.render_hz
        next_t = time.perf_counter()
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                with self._lock:
                    self._in_viser_loop(self._frame)
            except Exception as exc:  # noqa: BLE001 - keep rendering; show what broke
                log.exception("console render frame failed")
                self.panel.error(f"render: {type(exc).__name__}: {exc}")
            t1 = time.perf_counter()
            self.frame_times.append(t1 - t0)
            self._frame_stamps.append(t1)
            next_t = max(next_t + period, t1)
            self._stop.wait(next_t - t1)

    def _in_viser_loop(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` in viser's event loop thread and wait for it. Viser wakes its clients'
        senders with an asyncio.Event set by whichever thread queues a message, and an
        asyncio.Event is safe only in its loop's thread: frames queued from this thread raced
        the senders of many connected browsers (RuntimeError: deque mutated during iteration)."""
        done: concurrent.futures.Future = concurrent.futures.Future()

        def run() -> None:
            if done.set_running_or_notify_cancel():
                try:
                    done.set_result(fn())
                except BaseException as exc:  # noqa: BLE001 - handed to the render thread
                    done.set_exception(exc)

        try:
            self.server.get_event_loop().call_soon_threadsafe(run)
        except RuntimeError:  # the loop has closed: the console is stopping
            return
        try:
            done.result(timeout=FRAME_TIMEOUT)
        except concurrent.futures.TimeoutError:
            done.cancel()  # the loop is busy (or stopping): this frame is skipped

    def _frame(self) -> None:
        snap = self.loop.snapshot()
        now = time.monotonic()
        self.frames += 1
        with self.server.atomic():
            self.panel.release_holds(now)
            new = snap is not self._last_snap
            self._last_snap = snap
            if new or self._robots_behind:
                self._robots_behind = now - self._last_robots < 0.95 / self.robot_hz
                if not self._robots_behind:
                    self._last_robots = now
                    self._draw_robots(snap)
            if new:
                self._draw(snap, now)
            self.plots.send(now)
            self.remote_panel.frame(now)
            for c in (self.record, self.timeline_controls):
                if c is not None:
                    c.sync(now)
            if now - self._last_control >= 1.0 / CONTROL_HZ:
                self._last_control = now
                self.panel.show_control(self.loop.control(), now)
            if now - self._last_status >= 1.0 / STATUS_HZ:
                self._last_status = now
                self.panel.sync(snap, self.loop.stats(), self.render_stats()["render_hz"])

    def _draw_robots(self, snap: Snapshot) -> None:
        """Robot meshes and the volumes that move with them (at robot_hz)."""
        jaws = {m.robot: m.jaw for m in snap.masters}
        moved = [rv.update(r.q, jaws.get(r.name)) for rv, r in zip(self.robots, snap.robots)]
        self.cons.update_poses(self.robots, [r.tip.position for r in snap.robots], moved)
        for i, tool in self.tools.items():
            r = snap.robots[i]
            tool.update(r.shaft_a, r.shaft_b, r.tip.position)

    def _draw(self, snap: Snapshot, now: float) -> None:
        """Constraint shapes and colours, plots, tracking errors, ghosts, forces (at render_hz)."""
        if self.cons.update_geometry(snap.constraints):
            self._robots_behind = True  # pose the redrawn shapes at the next robot frame
        if self.shape_gizmos is not None:
            self.shape_gizmos.sync(snap.constraints, now)
        self.cons.update_states(snap.constraints)
        self.plots.follow(snap, self.timeline)
        for r in snap.robots:
            mk = self.marks.get(r.name)
            key = (r.tip.position, r.desired.position, r.desired.wxyz)
            if mk is None or key == mk["sent"]:
                continue
            mk["sent"] = key
            tip, des = np.asarray(key[0]), np.asarray(key[1])
            show = 1e3 * r.tracking_error_m >= ERROR_MIN_MM
            if show:
                mk["line"].points = np.array([[tip, des]], np.float32)
                set_pose(mk["label"], 0.5 * (tip + des))
                text = f"{1e3 * r.tracking_error_m:.1f} mm"
                if mk["label"].text != text:
                    mk["label"].text = text
            if mk["line"].visible != show:
                mk["line"].visible = show
                mk["label"].visible = show
            set_pose(mk["ghost"], des, key[2])
        for m in snap.masters:
            self.handles.draw(m, now - self._driven.get(m.name, -1e9) < DRIVE_HOLD_S)
        if self.endoscope is not None and snap.camera is not None:
            self.endoscope.update(snap.camera)
