"""The console's GUI panel: scene, parameters, constraints, clutches, run controls, status,
and a banner while the control loop is down (restarting or failed) or just restarted.

Every widget sends a command to the control loop. Every callback goes through
``Panel._guarded``: an ``InputError`` (or any other error) becomes a notification and the
status line, never an exception in viser's thread pool. Values shown are synchronised from
snapshots (so a change made through the API or another tab shows here) with a guard that
keeps such programmatic ``.value`` writes from sending a command back. A watch view
(``read_only``) shows the same widgets disabled and sends nothing.
"""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

from controller.solvers import available_solvers

from ..runtime import ControlLoop, ControlStatus, LoopStats, LoopUnavailable
from ..service.admission import CapacityError
from ..sim.errors import InputError
from ..sim.snapshot import Snapshot
from .teleop_panel import TeleopPanel

HOLD_HZ = 10.0  # the browser repeats a held button's callback at this rate
HOLD_RELEASE_S = 0.35  # no hold callback for this long = released
TOUCH_S = 1.0  # a widget edited less than this ago is not overwritten from snapshots
ERROR_SHOWN_S = 10.0
RESTARTED_SHOWN_S = 8.0  # the banner says "restarted" this long after a restart
BANNER = ('<div style="padding:0.6em 0.8em;border-radius:6px;font-weight:600;color:#fff;background:{bg}">'
          '{text}</div>')


@dataclass(frozen=True)
class PanelActions:
    """What the panel asks of its console: switch scene (by id), reset, notify(title, body, client),
    show or hide the gizmos that move constraint shapes; align a master's handle to its tool,
    the endoscope view on or off, the link of a master's gamepad page (``teleop_panel``)."""

    switch_scene: Callable[[str], None]
    reset: Callable[[], None]
    notify: Callable[[str, str, Any], None]
    show_gizmos: Callable[[bool], None] | None = None
    align: Callable[[str], None] | None = None
    endoscope: Callable[[bool], None] | None = None
    device_link: Callable[[str], str] | None = None


class Panel:
    """All GUI widgets of one attached control loop (rebuilt when the console attaches another)."""

    def __init__(self, gui: viser.GuiApi, loop: ControlLoop, snapshot: Snapshot, read_only: bool,
                 scene_choices: list[str] | None, actions: PanelActions):
        self.loop, self.read_only, self.actions = loop, read_only, actions
        self._quiet = threading.local()
        self._touched: dict[str, float] = {}
        self.holding: dict[str, float] = {}  # master -> last hold callback time
        self.handles: list[Any] = []
        self._error: tuple[str, float] | None = None
        self.title = loop.scene.title + (" (watch view)" if read_only else "")
        self.banner = gui.add_html("", visible=False)
        self._banner_key: tuple | None = None
        self._restarts, self._restarted_at = loop.control().restarts, -1e9
        self.status = gui.add_markdown(f"**{self.title}**  \nstarting...")
        self.handles += [self.banner, self.status]
        choices = list(scene_choices or [])
        if loop.scene.id not in choices:
            choices.append(loop.scene.id)
        self.scene = gui.add_dropdown("Scene", choices, initial_value=loop.scene.id,
                                      disabled=read_only or scene_choices is None)
        self.scene.on_update(self._guarded("scene", self._switch_scene))
        self.handles.append(self.scene)
        self._controller_folder(gui, snapshot)
        self._constraints_folder(gui, snapshot)
        self._masters_folder(gui, snapshot)
        self.teleop = TeleopPanel(self, gui, snapshot, actions.align, actions.endoscope, actions.device_link)
        f = gui.add_folder("Run")
        self.handles.append(f)
        with f:
            self.reset = gui.add_button("Reset", disabled=read_only, icon="refresh")
            self.pause = gui.add_button("Resume" if loop.paused else "Pause", disabled=read_only)
        self.reset.on_click(self._guarded("reset", lambda ev: actions.reset()))
        self.pause.on_click(self._guarded("pause", lambda ev: self.toggle_pause()))
        self.plots_folder = gui.add_folder("Plots (last 10 s)")
        self.handles.append(self.plots_folder)

    def _controller_folder(self, gui, snap: Snapshot) -> None:
        p, ro = snap.params, self.read_only
        scale = snap.masters[0].motion_scale if snap.masters else 1.0
        f = gui.add_folder("Controller")
        self.handles.append(f)
        with f:
            self.beta = gui.add_slider("beta", 0.0, 1.0, 0.01, p.beta, disabled=ro,
                                       hint="0: the first arm yields, 1: the second arm yields (eq. 6)")
            self.alpha = gui.add_number("alpha", p.alpha, min=0.0, max=1.0, step=0.001, disabled=ro)
            self.eta = gui.add_number("eta (1/s)", p.eta, min=0.001, max=10000.0, step=0.1, disabled=ro)
            self.eta_d = gui.add_number("eta_d (1/s)", p.eta_d, min=0.001, step=0.1, disabled=ro)
            self.scale = gui.add_number("motion scale", scale, min=0.001, max=10.0, step=0.01, disabled=ro)
            solvers = list(available_solvers())
            self.solver = gui.add_dropdown("QP solver", solvers, disabled=ro, initial_value=snap.solver.name
                                           if snap.solver.name in solvers else solvers[0])
        self.params = {"beta": self.beta, "alpha": self.alpha, "eta": self.eta, "eta_d": self.eta_d,
                       "motion_scale": self.scale}
        for key, h in self.params.items():
            h.on_update(self._guarded(key, self._param_cb(key, h)))
        self.solver.on_update(self._guarded("solver", lambda ev: self.loop.set_params(solver=self.solver.value)))

    def _constraints_folder(self, gui, snap: Snapshot) -> None:
        f = gui.add_folder("Constraints")
        self.handles.append(f)
        self.constraints: dict[str, Any] = {}
        self.safe: dict[str, tuple[str, Any]] = {}  # id -> (live key, number field in mm)
        with f:
            for c in snap.constraints:
                h = gui.add_checkbox(f"{c.id} ({c.kind})", c.enabled, disabled=self.read_only)
                h.on_update(self._guarded(c.id, self._constraint_cb(c.id, h)))
                self.constraints[c.id] = h
                key = "radius" if "radius" in c.geometry else "d_safe" if "d_safe" in c.geometry else None
                if key is not None:
                    n = gui.add_number(f"{c.id} {key} (mm)", round(1e3 * c.geometry[key], 6), min=0.0, step=0.1,
                                       disabled=self.read_only, hint="the safe distance (a sphere: its radius)")
                    n.on_update(self._guarded(f"{c.id} {key}", self._safe_cb(c.id, key, n)))
                    self.safe[c.id] = (key, n)
            movable = [c.id for c in snap.constraints if {"point", "center"} & set(c.geometry)]
            if movable and not self.read_only and self.actions.show_gizmos is not None:
                self.gizmos = gui.add_checkbox("Move shapes (gizmos)", False,
                                               hint="drag a plane, sphere or box: the constraint moves live")
                self.gizmos.on_update(self._guarded("gizmos", lambda ev: self.actions.show_gizmos(self.gizmos.value)))

    def _masters_folder(self, gui, snap: Snapshot) -> None:
        f = gui.add_folder("Masters")
        self.handles.append(f)
        self.clutch_toggles: dict[str, Any] = {}
        self.clutch_buttons: dict[str, Any] = {}
        with f:
            for m in snap.masters:
                b = gui.add_button(f"Hold to clutch {m.name}", disabled=self.read_only,
                                   hint="press and hold: the tool holds still while you move the handle")
                b.on_hold(self._guarded(f"hold {m.name}", self._hold_cb(m.name)), callback_hz=HOLD_HZ)
                t = gui.add_checkbox(f"Clutch {m.name} (toggle)", m.clutch, disabled=self.read_only)
                t.on_update(self._guarded(f"clutch {m.name}", self._toggle_cb(m.name, t)))
                self.clutch_buttons[m.name], self.clutch_toggles[m.name] = b, t

    # ------------------------------------------------------------------ callbacks
    def _guarded(self, what: str, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            if getattr(self._quiet, "on", False) or self.read_only:
                return
            self._touched[what] = time.monotonic()
            try:
                fn(event)
            except (InputError, LoopUnavailable) as exc:
                self.error(str(exc), getattr(event, "client", None))
            except Exception as exc:  # noqa: BLE001 - a callback must never die
                self.error(f"{what}: {type(exc).__name__}: {exc}", getattr(event, "client", None))
        return cb

    def _switch_scene(self, event: Any) -> None:
        """The scene menu: the console shows the other scene's loop; when the server has no room
        for it (CapacityError) or it fails, the menu goes back to this scene and says why."""
        try:
            self.actions.switch_scene(self.scene.value)
        except Exception as exc:
            self.set_quietly(self.scene, self.loop.scene.id)
            if not isinstance(exc, CapacityError):
                raise
            self.error(str(exc), getattr(event, "client", None), title="Scene not switched")

    def _param_cb(self, key: str, h) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            try:
                self.loop.set_params(**{key: float(h.value)})
            except InputError:
                self.set_quietly(h, self._param_value(key))  # show the value in force
                raise
        return cb

    def _constraint_cb(self, cid: str, h) -> Callable[[Any], None]:
        return lambda event: self.loop.set_constraint_enabled(cid, bool(h.value))

    def _safe_cb(self, cid: str, key: str, h) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            try:
                self.loop.set_constraint_geometry(cid, **{key: 1e-3 * float(h.value)})
            except InputError:
                self.set_quietly(h, round(1e3 * self.loop.snapshot().constraint(cid).geometry[key], 6))
                raise
        return cb

    def _toggle_cb(self, name: str, h) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            if name not in self.holding:
                self.loop.set_clutch(name, bool(h.value))
        return cb

    def _hold_cb(self, name: str) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            first = name not in self.holding
            self.holding[name] = time.monotonic()
            if first:
                self.loop.set_clutch(name, True)
        return cb

    def release_holds(self, now: float) -> None:
        """Release clutches whose hold button stopped repeating (called by the render loop)."""
        for name, t in list(self.holding.items()):
            if now - t > HOLD_RELEASE_S:
                self.holding.pop(name, None)
                try:
                    self.loop.set_clutch(name, bool(self.clutch_toggles[name].value))
                except (InputError, LoopUnavailable) as exc:
                    self.error(str(exc))

    def toggle_pause(self) -> None:
        if self.loop.paused:
            self.loop.resume()
        else:
            self.loop.pause()
        self.pause.label = "Resume" if self.loop.paused else "Pause"

    # ------------------------------------------------------------------ display
    def _param_value(self, key: str) -> float:
        snap = self.loop.snapshot()
        if key == "motion_scale":
            return snap.masters[0].motion_scale if snap.masters else 1.0
        return float(getattr(snap.params, key))

    def set_quietly(self, h, value) -> None:
        """Show a value without sending a command back."""
        if h.value == value:
            return
        self._quiet.on = True
        try:
            h.value = value
        finally:
            self._quiet.on = False

    def error(self, message: str, client: Any = None, title: str = "Input rejected") -> None:
        self._error = (message, time.monotonic())
        self.actions.notify(title, message, client)

    def show_control(self, st: ControlStatus, now: float) -> None:
        """The banner: red while the control loop is down, amber for a while after a restart."""
        if st.restarts != self._restarts:
            self._restarts, self._restarted_at = st.restarts, now
        if st.state == "failed":
            key = ("#c0392b", f"Control loop failed: {st.last_error}. Reset starts it again.")
        elif st.state == "restarting":
            key = ("#c0392b", f"Control loop down, restarting: {st.last_error}")
        elif now - self._restarted_at < RESTARTED_SHOWN_S:
            key = ("#d68910", f"Control loop restarted from its last state ({st.restarts} restart"
                   f"{'s' if st.restarts != 1 else ''}): {st.last_error}")
        else:
            key = None
        if key == self._banner_key:
            return
        self._banner_key = key
        if key is not None:
            self.banner.content = BANNER.format(bg=key[0], text=html.escape(key[1]))
        self.banner.visible = key is not None

    def sync(self, snap: Snapshot, stats: LoopStats, render_hz: float) -> None:
        """Status line and widget values from the latest snapshot (a few times a second)."""
        now = time.monotonic()
        fresh = lambda key: now - self._touched.get(key, -1e9) > TOUCH_S  # noqa: E731
        for key in ("beta", "alpha", "eta", "eta_d"):
            if fresh(key):
                self.set_quietly(self.params[key], float(getattr(snap.params, key)))
        if snap.masters and fresh("motion_scale"):
            self.set_quietly(self.scale, snap.masters[0].motion_scale)
        if fresh("solver") and snap.solver.name in self.solver.options:
            self.set_quietly(self.solver, snap.solver.name)
        for c in snap.constraints:
            h = self.constraints.get(c.id)
            if h is not None and fresh(c.id):
                self.set_quietly(h, c.enabled)
            key, n = self.safe.get(c.id, (None, None))
            if n is not None and fresh(f"{c.id} {key}") and key in c.geometry:
                self.set_quietly(n, round(1e3 * c.geometry[key], 6))
        for m in snap.masters:
            h = self.clutch_toggles.get(m.name)
            if h is not None and m.name not in self.holding and fresh(f"clutch {m.name}"):
                self.set_quietly(h, m.clutch)
        self.teleop.sync(snap, fresh)
        label = "Resume" if stats.paused else "Pause"
        if self.pause.label != label:
            self.pause.label = label
        self._show_status(snap, stats, render_hz, now)

    def _show_status(self, snap: Snapshot, stats: LoopStats, render_hz: float, now: float) -> None:
        errs = " · ".join(f"{r.name} {1e3 * r.tracking_error_m:.1f} mm" for r in snap.robots)
        status = (f"**{self.title}**  \n"
                  f"control {stats.rate_hz:.0f} Hz · solve {1e6 * stats.solve_time_median:.0f} us (median 1 s)"
                  f" · failed solves {snap.solver.failed_solves} · render {render_hz:.0f} fps  \n"
                  f"t = {snap.time:.2f} s{' · **paused**' if stats.paused else ''} · error {errs}")
        if self._error is not None:
            msg, t = self._error
            if now - t < ERROR_SHOWN_S:
                status += f"  \n**error:** {msg}"
            else:
                self._error = None
        if self.status.content != status:
            self.status.content = status

    def remove(self) -> None:
        """Remove the panel (a folder takes its widgets and plots with it)."""
        for h in self.handles:
            h.remove()
        self.handles.clear()
