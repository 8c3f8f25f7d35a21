"""The Teleoperation folder of the panel: operator presence, the endoscope view, and per master
its state, jaw, alignment, locks, registration frame and its gamepad page.

As on a dVRK console: "Operator present" (also the key P, from viser's command palette)
gates every master; a master shows its state (disabled, aligning with the angle still to go,
following, clutched); its jaw slider is the jaw command (the jaw follows at the scene's
jaw_rate); "Align" turns the handle to the tool's orientation (what the dVRK's motors do to
the MTM), which is what an absolute alignment waits for; the locks hold the translation or
the rotation of the tool's target. Widgets send commands through the panel's guard (an
error is a notification, never an exception) and are synchronised from snapshots.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable
from typing import Any

from ..sim.snapshot import MasterState, Snapshot

PRESENCE_KEY = "P"


class TeleopPanel:
    """The folder's widgets; ``panel`` (``Panel``) lends its guard and quiet setters. ``align(name)``,
    ``endoscope(on)`` and ``device_link(name)`` come from the console (None: not offered)."""

    def __init__(self, panel, gui, snap: Snapshot, align: Callable[[str], None] | None,
                 endoscope: Callable[[bool], None] | None, device_link: Callable[[str], str] | None):
        self.panel, loop, ro = panel, panel.loop, panel.read_only
        f = gui.add_folder("Teleoperation")
        panel.handles.append(f)
        self.masters: dict[str, dict[str, Any]] = {}
        with f:
            self.present = gui.add_checkbox("Operator present", snap.operator_present, disabled=ro,
                                            hint=f"without an operator no master drives its robot (key {PRESENCE_KEY})")
            self.present.on_update(panel._guarded("present", lambda ev: loop.set_operator_present(self.present.value)))
            self.endoscope = None
            if snap.camera is not None and endoscope is not None:
                self.endoscope = gui.add_checkbox(
                    "Endoscope view", False, hint="look through the scene's camera (its frustum in the normal view)")
                self.endoscope.on_update(panel._guarded("endoscope", lambda ev: endoscope(self.endoscope.value)))
            for m in snap.masters:
                self.masters[m.name] = self._master(gui, m, snap, align, device_link)
        self.key = None
        if not ro:
            self.key = gui.add_command("Toggle operator presence", hotkey=PRESENCE_KEY,
                                       description="operator present / away (no master drives its robot)")
            self.key.on_trigger(panel._guarded("present", lambda ev: loop.set_operator_present(
                not loop.snapshot().operator_present)))
            panel.handles.append(self.key)

    def _master(self, gui, m: MasterState, snap: Snapshot, align, device_link) -> dict[str, Any]:
        p, loop, ro, name = self.panel, self.panel.loop, self.panel.read_only, m.name
        w: dict[str, Any] = {"state": gui.add_markdown(self._state_text(m))}
        rng = loop.rig.jaw_range(loop.scene.robot_index(m.robot))
        if rng is not None and m.jaw_command is not None:
            lo, hi = (x if math.isfinite(x) else d for x, d in zip(rng, (-math.pi, math.pi)))
            w["jaw"] = gui.add_slider(f"{name} jaw (rad)", lo, hi, 0.01, m.jaw_command, disabled=ro,
                                      hint="the jaw command: the jaw follows at the scene's jaw rate")
            w["jaw"].on_update(p._guarded(f"jaw {name}", lambda ev: loop.set_jaw(name, float(w["jaw"].value))))
        w["align"] = gui.add_button(f"Align {name}", disabled=ro or align is None,
                                    hint="turn the handle to the tool's orientation (an absolute alignment needs it)")
        if align is not None:
            w["align"].on_click(p._guarded(f"align {name}", lambda ev: align(name)))
        w["alignment"] = gui.add_dropdown(f"{name} alignment", ("offset", "absolute"), initial_value=m.alignment,
                                          disabled=ro)
        w["alignment"].on_update(p._guarded(f"alignment {name}",
                                            lambda ev: loop.set_alignment(name, mode=w["alignment"].value)))
        for part in ("translation", "rotation"):
            h = w[part] = gui.add_checkbox(f"Lock {name} {part}", getattr(m, f"{part}_locked"), disabled=ro)
            h.on_update(p._guarded(f"{part} {name}", lambda ev, _part=part, _h=h: loop.set_locks(
                name, **{_part: bool(_h.value)})))
        if snap.camera is not None:
            w["registration"] = gui.add_dropdown(f"{name} moves in", ("world", "camera"),
                                                 initial_value=m.registration, disabled=ro)
            w["registration"].on_update(p._guarded(f"registration {name}", lambda ev: loop.set_registration(
                name, w["registration"].value)))
        if device_link is not None and not ro:
            w["device"] = gui.add_html(f'<a href="{html.escape(device_link(name))}" target="_blank" rel="noopener">'
                                       f'Gamepad / 3D mouse for {html.escape(name)}</a>')
        return w

    @staticmethod
    def _state_text(m: MasterState) -> str:
        extra = f" ({math.degrees(m.alignment_error):.1f} deg to go)" if m.state == "aligning" else ""
        return f"**{m.name}**: {m.state}{extra}"

    def sync(self, snap: Snapshot, fresh: Callable[[str], bool]) -> None:
        """Widget values from a snapshot (a widget the operator just touched is left alone)."""
        p = self.panel
        if fresh("present"):
            p.set_quietly(self.present, snap.operator_present)
        for m in snap.masters:
            w = self.masters[m.name]
            text = self._state_text(m)
            if w["state"].content != text:
                w["state"].content = text
            if "jaw" in w and fresh(f"jaw {m.name}") and m.jaw_command is not None:
                p.set_quietly(w["jaw"], m.jaw_command)
            if fresh(f"alignment {m.name}"):
                p.set_quietly(w["alignment"], m.alignment)
            for part in ("translation", "rotation"):
                if fresh(f"{part} {m.name}"):
                    p.set_quietly(w[part], getattr(m, f"{part}_locked"))
            if "registration" in w and fresh(f"registration {m.name}"):
                p.set_quietly(w["registration"], m.registration)
