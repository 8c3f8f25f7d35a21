"""The console's remote arms and masters: a status panel per link, Enable and Home, the setpoint ghost.

A session whose robots are real CRTK arms carries a ``RemoteLinks`` (``LiveSession.remote``); the
console asks ``links()`` for it each frame, so a link attached after the console was built shows too.
Per link (``LinkStatus``) the folder "Remote arms and masters" shows: the transport and namespace,
the operating state and homed (arms), the measurement rate and age, why it holds (red when the arm or
its measurements are at fault, amber when it waits for the operator), and whether a master's force
is at its bound. An operator console has an Enable and a Home button per arm, which call
``request_state`` (vfi-teleop sends neither by itself); a watch console has none, and its gate
(``gate``) refuses a widget message from a watch client anyway.

A remote arm is drawn at its measured pose (the session's q, as every robot); its setpoint (the
last ``servo_jp`` sent, ``LinkStatus.setpoint``) is a ghost: a translucent copy of the robot at those
joints, hidden while there is none.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ..bridge.remote.status import OPERATOR_REQUESTS, LinkStatus, RemoteLinks
from .robot import RobotVisual

TEXT_HZ = 4.0  # the status texts (age, rate) are refreshed this often
GHOST_RGB = (80, 160, 255)
GHOST_OPACITY = 0.35
RED, AMBER, GREEN = "#c0392b", "#d68910", "#1e8449"
FOLDER = "Remote arms and masters"


def severity(s: LinkStatus) -> str | None:
    """The colour of why ``s`` holds: None (it drives), RED (the arm or its measurements are at fault),
    AMBER (it waits for the operator: not engaged yet, or the operator is away)."""
    if s.holding is None:
        return None
    if s.kind == "arm" and (s.operating_state != "ENABLED" or not s.homed):
        return RED
    if any(word in s.holding for word in ("measured", "operating_state", "stream")):
        return RED
    return AMBER


def status_html(s: LinkStatus) -> str:
    """One link's status as the panel shows it (HTML, every value escaped)."""
    e = html.escape
    rows = [f"<b>{e(s.name)}</b> ({s.kind}) &middot; {e(s.transport)} <code>{e(s.namespace)}</code>"]
    if s.kind == "arm":
        homed = "?" if s.homed is None else "yes" if s.homed else "no"
        rows.append(f"state <b>{e(s.operating_state or 'none yet')}</b> &middot; homed {homed}")
    age = ("no sample yet" if s.age_s is None else f"age {1e3 * s.age_s:.0f} ms" if s.age_s < 1.0
           else f"age {s.age_s:.1f} s")
    rate = f"{s.rate_hz:.0f} Hz" if math.isfinite(s.rate_hz) else "? Hz"
    rows.append(f"{'measured_js' if s.kind == 'arm' else 'measured_cp'} {rate} &middot; {age}")
    colour = severity(s)
    if colour is None:
        rows.append(f'<span style="color:{GREEN}">{"commanded" if s.kind == "arm" else "driving"}</span>')
    else:
        rows.append(f'<span style="color:{colour};font-weight:600">holds: {e(s.holding)}</span>')
    if s.force_saturated:
        rows.append(f'<span style="color:{AMBER};font-weight:600">force saturated (at its bound)</span>')
    return '<div style="font-size:0.85em;line-height:1.35">' + "<br>".join(rows) + "</div>"


class RemotePanel:
    """The folder, buttons and ghosts of one attached loop; ``frame(now)`` each render frame.

    ``links()``: the session's ``RemoteLinks`` or None; ``robots``: the console's ``RobotVisual``s by
    robot name (a ghost copies one); ``error(message, client)``: the panel's notification.
    """

    def __init__(self, server, links: Callable[[], RemoteLinks | None], robots: dict[str, RobotVisual], root: str,
                 read_only: bool, order: float, error: Callable[[str, Any], None]):
        self.server, self.links, self.robots, self.root = server, links, robots, root
        self.read_only, self.order, self.error = read_only, order, error
        self.folder = None
        self.texts: dict[str, Any] = {}
        self.buttons: dict[tuple[str, str], Any] = {}
        self.ghosts: dict[str, tuple[Any, RobotVisual]] = {}
        self._layout: tuple | None = None
        self._last_text = -1e9

    def frame(self, now: float) -> None:
        """Statuses now: build the folder when the links appear or change, pose the ghosts, and
        refresh the texts at ``TEXT_HZ``. A link that cannot tell is shown as such, never raised."""
        links = self.links()
        if links is None:
            if self._layout is not None:
                self.remove()
            return
        try:
            statuses = list(links.statuses())
        except Exception as exc:  # noqa: BLE001 - a broken link must not stop the console's frames
            self._show_failure(f"the remote links gave no status: {type(exc).__name__}: {exc}")
            return
        layout = tuple((s.name, s.kind) for s in statuses)
        if layout != self._layout:
            self.remove()
            self._build(statuses)
            self._layout = layout
        for s in statuses:
            self._pose_ghost(s)
        if now - self._last_text >= 1.0 / TEXT_HZ:
            self._last_text = now
            for s in statuses:
                text = status_html(s)
                h = self.texts.get(s.name)
                if h is not None and h.content != text:
                    h.content = text

    def request(self, name: str, command: str, client: Any = None) -> None:
        """What an Enable or Home button calls: the operator's ``command`` to arm ``name``."""
        if self.read_only:
            return
        links = self.links()
        try:
            if links is None:
                raise ValueError("this session has no remote robots")
            links.request_state(name, command)
        except Exception as exc:  # noqa: BLE001 - a refused or failed request is a notification
            self.error(f"{command} {name}: {exc}", client)

    def remove(self) -> None:
        if self.folder is not None:
            self.folder.remove()
        for frame, _ in self.ghosts.values():
            frame.remove()
        self.folder, self.texts, self.buttons, self.ghosts, self._layout = None, {}, {}, {}, None

    # ------------------------------------------------------------------ building
    def _build(self, statuses: list[LinkStatus]) -> None:
        gui = self.server.gui
        self.folder = gui.add_folder(FOLDER, order=self.order)
        with self.folder:
            for s in statuses:
                self.texts[s.name] = gui.add_html(status_html(s))
                if s.kind == "arm" and not self.read_only:
                    for command in OPERATOR_REQUESTS:
                        b = gui.add_button(f"{command.capitalize()} {s.name}", hint=f"send state_command {command} "
                                           f"to {s.namespace} (only when you ask)")
                        b.on_click(lambda ev, n=s.name, c=command: self.request(n, c, getattr(ev, "client", None)))
                        self.buttons[(s.name, command)] = b
        self._last_text = -1e9
        for s in statuses:
            rv = self.robots.get(s.name)
            if s.kind == "arm" and rv is not None:
                path = f"{self.root}/remote_ghosts/{s.name}"
                frame = self.server.scene.add_frame(path, show_axes=False, visible=False)
                ghost = RobotVisual(self.server.scene, rv.robot, path, color=GHOST_RGB, opacity=GHOST_OPACITY)
                self.ghosts[s.name] = (frame, ghost)

    def _pose_ghost(self, s: LinkStatus) -> None:
        hit = self.ghosts.get(s.name)
        if hit is None:
            return
        frame, ghost = hit
        q = None if s.setpoint is None else np.asarray(s.setpoint, float)
        show = q is not None and q.shape == (ghost.robot.n,) and bool(np.isfinite(q).all())
        if show:
            ghost.update(q)
        if frame.visible != show:
            frame.visible = show

    def _show_failure(self, text: str) -> None:
        if self.folder is None:
            self.folder = self.server.gui.add_folder(FOLDER, order=self.order)
        self._layout = ("failed",)  # the links' layout is built again when they answer
        if "failed" not in self.texts:
            with self.folder:
                self.texts["failed"] = self.server.gui.add_html("")
        content = f'<span style="color:{RED};font-weight:600">{html.escape(text)}</span>'
        if self.texts["failed"].content != content:
            self.texts["failed"].content = content
