"""The render processes of a server's sessions (``app.render.process``): started when images are wanted.

A session whose scene has a ``[camera]`` gets a render process when its images are first asked
for (``latest_image``, or a recording with images) and keeps it while they are: one nobody asked
for in ``IDLE_AFTER`` s and that no recording takes from is stopped (drawing costs a core's
share; an unwatched session should not pay it). A session that switches scene or closes stops
its own (``stop_session``); the next ask starts one for the loop it runs then.

When the renderer cannot start on this machine (no moderngl, no EGL/GL), the process says why
once; that one line is kept (``unavailable``) and given by ``why_no_image`` to every session,
without trying again.
"""

from __future__ import annotations

import threading
import time

from ..render.process import DEFAULT_RATE_HZ, RenderProcess

IDLE_AFTER = 30.0  # s without an ask or a recording before a session's render process stops


class SessionRenders:
    """Render processes by session id (module docstring)."""

    def __init__(self, rate_hz: float = DEFAULT_RATE_HZ, idle_after: float = IDLE_AFTER):
        self.rate_hz, self.idle_after = rate_hz, idle_after
        self.unavailable: str | None = None  # why this machine cannot render, once known
        self._procs: dict[str, tuple[RenderProcess, float]] = {}  # sid -> (process, last asked, monotonic)
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._watcher: threading.Thread | None = None

    def process(self, live) -> RenderProcess | None:
        """The session's render process for its loop now, started if needed (None: no camera, or no GL)."""
        if live.loop.scene.camera is None or self.unavailable is not None:
            return None
        self._release_idle()
        with self._lock:
            held = self._procs.get(live.id)
            if held is not None and (held[0].loop is not live.loop or held[0].state in ("failed", "stopped")):
                held[0].stop()
                held = None
            proc = held[0] if held is not None else RenderProcess(live.loop, self.rate_hz).start()
            self._procs[live.id] = (proc, time.monotonic())
            if self._watcher is None:
                self._watcher = threading.Thread(target=self._watch, name="render-release", daemon=True)
                self._watcher.start()
        return proc

    def latest_image(self, live, eye: int = 0) -> bytes | None:
        """The session's newest endoscope JPEG (``eye`` 0: left, 1: right of a stereo camera); None
        while there is none (the process starting, no camera, no GL: ``why_no_image`` says which)."""
        proc = self.process(live)
        if proc is None:
            return None
        self._note(proc)
        image = proc.latest
        return image.jpegs[eye] if image is not None and eye < len(image.jpegs) else None

    def why_no_image(self, live) -> str | None:
        """Why the session has no image now, in one line (None: it has one)."""
        if live.loop.scene.camera is None:
            return f"scene {live.scene_id!r} declares no [camera]: no endoscope images"
        if self.unavailable is not None:
            return self.unavailable
        proc = self.process(live)
        if proc.state == "starting" or (proc.state == "running" and proc.latest is None):
            return "the render process is starting (about a second)"
        return None if proc.state == "running" else proc.reason

    def wait_ready(self, live, timeout: float = 60.0) -> RenderProcess | None:
        """The session's render process once it draws (None: it cannot, ``why_no_image`` says why)."""
        proc = self.process(live)
        if proc is None or not proc.wait_ready(timeout):
            self._note(proc)
            return None
        return proc

    def _note(self, proc: RenderProcess | None) -> None:
        """Keep the machine's reason when the renderer is unavailable (GL is missing for every session)."""
        if proc is not None and proc.state == "unavailable":
            self.unavailable = proc.reason

    def stop_session(self, sid: str) -> None:
        with self._lock:
            held = self._procs.pop(sid, None)
        if held is not None:
            held[0].stop()

    def close(self) -> None:
        self._closed.set()
        for sid in list(self._procs):
            self.stop_session(sid)

    def _watch(self) -> None:
        while not self._closed.wait(min(5.0, self.idle_after)):
            self._release_idle()

    def _release_idle(self) -> None:
        now = time.monotonic()
        with self._lock:
            idle = [sid for sid, (p, asked) in self._procs.items()
                    if p.subscribers == 0 and now - asked > self.idle_after]
        for sid in idle:
            self.stop_session(sid)
