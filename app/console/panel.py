"""The console's GUI panel: scene, parameters, constraints, clutches, run controls, status.

Every callback goes through ``Panel._guarded``: an ``InputError`` (or any other
error) from the session becomes a notification and the status line, never an
exception in viser's thread pool. Values shown are synchronised from snapshots
(so a change made through the API or another tab shows here) with a guard that
keeps such programmatic ``.value`` writes from calling the session again.
A watch view (``read_only``) shows the same widgets disabled.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from controller.solvers import available_solvers

from .session import InputError

if TYPE_CHECKING:
    from .console import Console

HOLD_HZ = 10.0  # the browser repeats a held button's callback at this rate
HOLD_RELEASE_S = 0.35  # no hold callback for this long = released
TOUCH_S = 1.0  # a widget edited less than this ago is not overwritten from snapshots


class Panel:
    """All GUI widgets of one attached session (rebuilt by ``Console.attach``)."""

    def __init__(self, console: Console, snapshot: dict):
        self.c = console
        gui = console.server.gui
        ro = console.read_only
        rt = console.realtime
        session = rt.session
        self._quiet = threading.local()
        self._touched: dict[str, float] = {}
        self.holding: dict[str, float] = {}  # master -> last hold callback time
        self.handles: list[Any] = []
        p = snapshot["params"]
        masters = snapshot["masters"]
        scale = masters[0]["motion_scale"] if masters else 1.0

        title = session.scene.title + (" (watch view)" if ro else "")
        self.status = gui.add_markdown(f"**{title}**  \nstarting...")
        self.handles.append(self.status)

        choices = list(console.scene_choices)
        if session.scene.id not in choices:
            choices.append(session.scene.id)
        self.scene = gui.add_dropdown("Scene", choices, initial_value=session.scene.id, disabled=ro)
        self.scene.on_update(self._guarded("scene", lambda ev: console.switch_scene(self.scene.value)))
        self.handles.append(self.scene)

        f = gui.add_folder("Controller")
        self.handles.append(f)
        with f:
            self.beta = gui.add_slider("beta", 0.0, 1.0, 0.01, float(p["beta"]), disabled=ro,
                                       hint="0: the first arm yields, 1: the second arm yields (eq. 6)")
            self.alpha = gui.add_number("alpha", float(p["alpha"]), min=0.0, max=1.0, step=0.001, disabled=ro)
            self.eta = gui.add_number("eta (1/s)", float(p["eta"]), min=0.001, max=10000.0, step=0.1, disabled=ro)
            self.eta_d = gui.add_number("eta_d (1/s)", float(p["eta_d"]), min=0.001, step=0.1, disabled=ro)
            self.scale = gui.add_number("motion scale", float(scale), min=0.001, max=10.0, step=0.01, disabled=ro)
            solvers = list(available_solvers())
            self.solver = gui.add_dropdown("QP solver", solvers, initial_value=snapshot["solver"]["name"]
                                           if snapshot["solver"]["name"] in solvers else solvers[0], disabled=ro)
        self.params = {"beta": self.beta, "alpha": self.alpha, "eta": self.eta, "eta_d": self.eta_d,
                       "motion_scale": self.scale}
        for key, h in self.params.items():
            h.on_update(self._guarded(key, self._param_cb(key, h)))
        self.solver.on_update(self._guarded("solver", lambda ev: session.set_params(solver=self.solver.value)))

        f = gui.add_folder("Constraints")
        self.handles.append(f)
        self.constraints: dict[str, Any] = {}
        with f:
            for cs in snapshot["constraints"]:
                cid = cs["id"]
                h = gui.add_checkbox(f"{cid} ({cs['kind']})", bool(cs["enabled"]), disabled=ro)
                h.on_update(self._guarded(cid, self._constraint_cb(cid, h)))
                self.constraints[cid] = h

        f = gui.add_folder("Masters")
        self.handles.append(f)
        self.clutch_toggles: dict[str, Any] = {}
        self.clutch_buttons: dict[str, Any] = {}
        with f:
            for m in masters:
                name = m["name"]
                b = gui.add_button(f"Hold to clutch {name}", disabled=ro,
                                   hint="press and hold: the tool holds still while you move the handle")
                b.on_hold(self._guarded(f"hold {name}", self._hold_cb(name)), callback_hz=HOLD_HZ)
                t = gui.add_checkbox(f"Clutch {name} (toggle)", bool(m["clutch"]), disabled=ro)
                t.on_update(self._guarded(f"clutch {name}", self._toggle_cb(name, t)))
                self.clutch_buttons[name], self.clutch_toggles[name] = b, t

        f = gui.add_folder("Run")
        self.handles.append(f)
        with f:
            self.reset = gui.add_button("Reset", disabled=ro, icon="refresh")
            self.pause = gui.add_button("Resume" if rt.paused else "Pause", disabled=ro)
        self.reset.on_click(self._guarded("reset", lambda ev: console.reset()))
        self.pause.on_click(self._guarded("pause", lambda ev: self.toggle_pause()))

        self.plots_folder = gui.add_folder("Plots (last 10 s)")
        self.handles.append(self.plots_folder)
        self._error: tuple[str, float] | None = None

    # ------------------------------------------------------------------ callbacks
    def _guarded(self, what: str, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            if getattr(self._quiet, "on", False) or self.c.read_only:
                return
            self._touched[what] = time.monotonic()
            try:
                fn(event)
            except InputError as exc:
                self.error(str(exc), getattr(event, "client", None))
            except Exception as exc:  # noqa: BLE001 - a callback must never die
                self.error(f"{what}: {type(exc).__name__}: {exc}", getattr(event, "client", None))
        return cb

    def _param_cb(self, key: str, h) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            try:
                self.c.realtime.session.set_params(**{key: float(h.value)})
            except InputError:
                self.set_quietly(h, self._param_value(key))  # show the value in force
                raise
        return cb

    def _constraint_cb(self, cid: str, h) -> Callable[[Any], None]:
        return lambda event: self.c.realtime.session.set_constraint_enabled(cid, bool(h.value))

    def _toggle_cb(self, name: str, h) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            if name not in self.holding:
                self.c.realtime.session.set_clutch(name, bool(h.value))
        return cb

    def _hold_cb(self, name: str) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            first = name not in self.holding
            self.holding[name] = time.monotonic()
            if first:
                self.c.realtime.session.set_clutch(name, True)
        return cb

    def release_holds(self, now: float) -> None:
        """Release clutches whose hold button stopped repeating (called by the render loop)."""
        for name, t in list(self.holding.items()):
            if now - t > HOLD_RELEASE_S:
                self.holding.pop(name, None)
                try:
                    self.c.realtime.session.set_clutch(name, bool(self.clutch_toggles[name].value))
                except InputError as exc:
                    self.error(str(exc))

    def toggle_pause(self) -> None:
        rt = self.c.realtime
        if rt.paused:
            rt.resume()
        else:
            rt.pause()
        self.pause.label = "Resume" if rt.paused else "Pause"

    # ------------------------------------------------------------------ display
    def _param_value(self, key: str) -> float:
        s = self.c.realtime.session
        if key == "motion_scale":
            return next(iter(s.masters.values())).mapping.motion_scale if s.masters else 1.0
        return float(getattr(s.params, key))

    def set_quietly(self, h, value) -> None:
        """Show a value without calling the session back."""
        if h.value == value:
            return
        self._quiet.on = True
        try:
            h.value = value
        finally:
            self._quiet.on = False

    def error(self, message: str, client: Any = None) -> None:
        self._error = (message, time.monotonic())
        self.c.notify("Input rejected", message, client)

    def sync(self, snap: dict, stats: dict, render_hz: float) -> None:
        """Status line and widget values from the latest snapshot (a few times a second)."""
        now = time.monotonic()
        fresh = lambda key: now - self._touched.get(key, -1e9) > TOUCH_S  # noqa: E731
        p = snap["params"]
        for key in ("beta", "alpha", "eta", "eta_d"):
            if fresh(key):
                self.set_quietly(self.params[key], float(p[key]))
        if snap["masters"] and fresh("motion_scale"):
            self.set_quietly(self.scale, float(snap["masters"][0]["motion_scale"]))
        if fresh("solver") and snap["solver"]["name"] in self.solver.options:
            self.set_quietly(self.solver, snap["solver"]["name"])
        for c in snap["constraints"]:
            h = self.constraints.get(c["id"])
            if h is not None and fresh(c["id"]):
                self.set_quietly(h, bool(c["enabled"]))
        for m in snap["masters"]:
            h = self.clutch_toggles.get(m["name"])
            if h is not None and m["name"] not in self.holding and fresh(f"clutch {m['name']}"):
                self.set_quietly(h, bool(m["clutch"]))
        label = "Resume" if stats.get("paused") else "Pause"
        if self.pause.label != label:
            self.pause.label = label
        errs = " · ".join(f"{r['name']} {r['tracking_error_mm']:.1f} mm" for r in snap["robots"])
        status = (f"**{self.c.realtime.session.scene.title}**{' (watch view)' if self.c.read_only else ''}  \n"
                  f"control {stats['rate_hz']:.0f} Hz · solve {1e6 * stats['solve_time_median']:.0f} us (median 1 s)"
                  f" · failed solves {snap['solver']['failed_solves']} · render {render_hz:.0f} fps  \n"
                  f"t = {snap['time']:.2f} s{' · **paused**' if stats.get('paused') else ''} · error {errs}")
        if self._error is not None:
            msg, t = self._error
            if now - t < 10.0:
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
