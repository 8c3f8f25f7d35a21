"""The console's recording widgets: Record / Stop with the elapsed time and a download link
(an operator console), and the timeline of a replay (slider, play / pause, speed).

Record starts an MCAP recording of the session in the server's recordings folder (the
registry's ``SessionRecordings``); the link downloads it through the API, relative to the
console's page (``/console/{id}/`` -> ``/api/sessions/{id}/recordings/{rid}``), so it works
behind a path prefix. A replay's timeline drives a ``ReplayLoop``: dragging the slider
seeks, the slider follows the time while playing.
"""

from __future__ import annotations

import html
import threading
from collections.abc import Callable
from typing import Any

import viser

from ..recording.playback import SPEEDS

SYNC_HZ = 4.0


class RecordControls:
    """Record / Stop for one session (``recordings``: start(), stop(rid), latest(), session_id)."""

    def __init__(self, gui: viser.GuiApi, recordings: Any, error: Callable[[str, Any], None],
                 order: float | None = None):
        self.recordings, self.error = recordings, error
        self.folder = gui.add_folder("Record (MCAP)", order=order)
        with self.folder:
            self.button = gui.add_button("Record", icon=None, color="red",
                                         hint="record every control period as MCAP (ROS 2 messages, CRTK names)")
            self.status = gui.add_html("")
        self.button.on_click(self._clicked)
        self._last = -1e9
        self._shown: tuple | None = None
        self.sync(0.0, force=True)

    def _clicked(self, event: Any) -> None:
        try:
            latest = self.recordings.latest()
            if latest is not None and latest["state"] == "recording":
                self.recordings.stop(latest["id"])
            else:
                self.recordings.start()
        except Exception as exc:  # noqa: BLE001 - a refused start (busy, no room) is shown, never raised
            self.error(str(exc), getattr(event, "client", None))
        self.sync(0.0, force=True)

    def sync(self, now: float, force: bool = False) -> None:
        """Button label, elapsed time, size and link from the session's latest recording."""
        if not force and now - self._last < 1.0 / SYNC_HZ:
            return
        self._last = now
        r = self.recordings.latest()
        recording = r is not None and r["state"] == "recording"
        label = "Stop recording" if recording else "Record"
        if self.button.label != label:
            self.button.label = label
        key = None if r is None else (r["id"], r["state"], round(r["duration"] or 0.0, 1), r["size"] // 100_000)
        if key == self._shown:
            return
        self._shown = key
        self.status.content = "" if r is None else self._text(r)

    def _text(self, r: dict) -> str:
        href = f"../../api/sessions/{self.recordings.session_id}/recordings/{r['id']}"
        what = "recording" if r["state"] == "recording" else r["state"]
        why = f"<br><small>{html.escape(r['reason'])}</small>" if r.get("reason") and r["state"] != "recording" else ""
        return (f"<div><b>{what}</b> {r['duration'] or 0.0:.1f} s · {r['size'] / 1e6:.1f} MB<br>"
                f"<a href=\"{html.escape(href)}\" download>download {html.escape(r['id'])}.mcap</a>{why}</div>")

    def remove(self) -> None:
        self.folder.remove()


class TimelineControls:
    """A replay's timeline: a slider over the recording's time, play / pause and speed."""

    def __init__(self, gui: viser.GuiApi, timeline: Any, name: str):
        self.timeline = timeline
        self._quiet = threading.local()
        t0, t1 = timeline.start_time, timeline.end_time
        step = max(timeline.run.dt * timeline.run.stride, (t1 - t0) / 10_000 if t1 > t0 else 0.001)
        self.folder = gui.add_folder("Replay", order=-1.0)
        with self.folder:
            self.info = gui.add_markdown(f"**{html.escape(name)}** · {t1 - t0:.2f} s recorded")
            self.slider = gui.add_slider("time (s)", t0, max(t1, t0 + step), step, t0)
            self.play = gui.add_button("Play", hint="play from here at the chosen speed")
            self.speed = gui.add_dropdown("speed", [f"{s:g}x" for s in SPEEDS], initial_value="1x")
        self.slider.on_update(self._seek)
        self.play.on_click(lambda event: self._toggle())
        self.speed.on_update(lambda event: timeline.set_speed(float(self.speed.value.rstrip("x"))))
        self._last = -1e9

    def _seek(self, event: Any) -> None:
        if not getattr(self._quiet, "on", False):
            self.timeline.seek(float(self.slider.value))

    def _toggle(self) -> None:
        if self.timeline.playing:
            self.timeline.pause()
        else:
            self.timeline.play()
        self.sync(0.0, force=True)

    def sync(self, now: float, force: bool = False) -> None:
        """The slider follows the time while playing; the button says what a click does."""
        if not force and now - self._last < 1.0 / (2 * SYNC_HZ):
            return
        self._last = now
        playing = self.timeline.playing
        label = "Pause" if playing else "Play"
        if self.play.label != label:
            self.play.label = label
        t = round(self.timeline.time, 6)
        if playing and abs(self.slider.value - t) > 1e-9:
            self._quiet.on = True
            try:
                self.slider.value = min(max(t, self.slider.min), self.slider.max)
            finally:
                self._quiet.on = False

    def remove(self) -> None:
        self.folder.remove()
