"""Live sessions of one server: create, list, get, delete; operator tokens; share links.

Each live session is a control loop (``app.runtime``) on one scene: stepped on request, or
in real time in a thread or a process of its own. A realtime session gets an operator
console when the registry has a console factory, and lazily, on the first watch request, a
read-only watch console. Consoles listen on ``CONSOLE_HOST`` (loopback) only: browsers reach
them through the web server, which checks the operator token and relays each websocket. Every session has an operator token (``secrets.token_urlsafe(16)``)
needed to change it; reading its state needs none. The number of live sessions is bounded;
past the bound ``create`` raises SessionLimitError (unless an idle session can be evicted).

Share links are short codes for a configuration ``{"scene", "overrides"}`` stored here;
opening one builds a new session with that configuration.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..runtime import ControlLoop, start_loop
from ..sim import commands
from ..sim.errors import InputError
from ..sim.scene import Scene, load_scene, scene_ids
from ..sim.snapshot import Snapshot
from .config import check_overrides, current_overrides, scene_with_overrides
from .recordings import RecordingStore

MAX_SESSIONS = 8
MAX_LINKS = 10_000
EVICT_IDLE_AFTER = 900.0
"""s: past the session limit, a non-pinned session unused for this long (and with no
console clients, when the console can tell) is closed to make room."""

CONSOLE_HOST = "127.0.0.1"

DEVICE_LINK = "../../device/{id}/{name}?token={token}"
"""A master's gamepad page, relative to its operator console's page (``/console/{id}/``)."""

ConsoleFactory = Callable[..., Any]
"""(loop, host=, port=, read_only=, scene_choices=, on_switch_scene=, recordings=, device_link=) -> a console with
``host`` and ``port`` (where it listens), ``admit(raw) -> (pass on, reason to close or None)``
for each message a browser sends, ``attach(loop)``, ``client_count()`` and ``stop()``."""


class SessionLimitError(RuntimeError):
    """Too many live sessions."""


class UnknownSession(KeyError):
    def __init__(self, sid: str, known: list[str]):
        super().__init__(sid)
        self.sid, self.known = sid, known

    def __str__(self) -> str:
        return f"unknown session {self.sid!r}; live sessions: {', '.join(self.known) or '(none)'}"


@dataclass
class LiveSession:
    id: str
    base: Scene  # the scene file, without overrides
    loop: ControlLoop
    token: str
    overrides: dict[str, Any]
    origin: str = "api"
    pinned: bool = False
    created: float = field(default_factory=time.time)
    last_used: float = field(default_factory=time.monotonic)
    console: Any = None
    watch_console: Any = None

    @property
    def scene(self) -> Scene:
        return self.loop.scene

    @property
    def scene_id(self) -> str:
        return self.loop.scene.id

    @property
    def is_realtime(self) -> bool:
        return self.loop.realtime

    def state(self) -> Snapshot:
        return self.loop.snapshot()

    def check_token(self, token: str | None) -> bool:
        return bool(token) and hmac.compare_digest(str(token).encode(), self.token.encode())

    def configuration(self) -> dict[str, Any]:
        """The current configuration: scene and what differs from its file (for share links)."""
        return {"scene": self.scene_id, "overrides": current_overrides(self.base, self.state())}

    def reset_command(self) -> commands.Reset:
        """Back to the configured start: the scene with its overrides, the masters at their poses."""
        return commands.reset(self.scene, self.overrides.get("masters"))

    def touch(self) -> None:
        self.last_used = time.monotonic()

    def console_clients(self) -> int | None:
        """Browser tabs connected to this session's consoles (None: no console to ask)."""
        if self.console is None and self.watch_console is None:
            return None
        n = 0
        for c in (self.console, self.watch_console):
            try:
                n += c.client_count() if c is not None else 0
            except Exception:  # noqa: BLE001 - a console that cannot tell counts as unwatched
                pass
        return n


def _short(config: dict) -> str:
    digest = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).digest()
    return base64.urlsafe_b64encode(digest).decode()[:10]


class Registry:
    """The live sessions of one server."""

    def __init__(self, console_factory: ConsoleFactory | None = None, max_sessions: int = MAX_SESSIONS,
                 evict_idle_after: float = EVICT_IDLE_AFTER, control_process: bool = False,
                 recordings: RecordingStore | None = None):
        self.console_factory = console_factory
        self.recordings = recordings if recordings is not None else RecordingStore()
        self.control_process = control_process  # realtime loops in processes of their own
        self.max_sessions = max_sessions
        self.evict_idle_after = evict_idle_after
        self._lock = threading.RLock()
        self._sessions: dict[str, LiveSession] = {}
        self._pending = 0
        self._links: OrderedDict[str, dict] = OrderedDict()
        self.streams = 0  # open state streams (for tests and stats)
        self.streams_opened = 0  # state streams ever opened

    # ------------------------------------------------------------------ sessions
    def create(self, scene_id: str, overrides: dict[str, Any] | None = None, realtime: bool = True,
               pinned: bool = False, origin: str = "api", session_id: str | None = None) -> LiveSession:
        """A new live session on ``scene_id`` with normalised ``overrides`` (see config).

        Raises SceneError (unknown scene), InputError (bad override) or SessionLimitError;
        nothing is registered or left running when it raises."""
        overrides = dict(overrides or {})
        base = load_scene(scene_id)
        check_overrides(base, overrides)
        scene = scene_with_overrides(base, overrides)
        start = commands.reset(scene, overrides.get("masters"))
        self._reserve()
        loop = None
        try:
            loop = start_loop(scene, realtime, self.control_process, [start])
            sid = session_id or secrets.token_hex(4)
            live = LiveSession(sid, base, loop, secrets.token_urlsafe(16), overrides, origin, pinned)
            if realtime and self.console_factory is not None:
                link = lambda name, _id=sid, _t=live.token: DEVICE_LINK.format(id=_id, name=name, token=_t)  # noqa: E731
                live.console = self.console_factory(
                    loop, host=CONSOLE_HOST, port=0, read_only=False, scene_choices=scene_ids(),
                    on_switch_scene=lambda new_scene, _id=sid: self.switch_scene(_id, new_scene),
                    recordings=SessionRecordings(self.recordings, sid, lambda _id=sid: self.get(_id)),
                    device_link=link)
        except BaseException:
            if loop is not None:
                loop.stop()
            with self._lock:
                self._pending -= 1
            raise
        with self._lock:
            self._pending -= 1
            self._sessions[sid] = live
        return live

    def _reserve(self) -> None:
        with self._lock:
            if len(self._sessions) + self._pending >= self.max_sessions:
                victim = self._idle_victim()
                if victim is None:
                    raise SessionLimitError(
                        f"too many live sessions (the limit is {self.max_sessions}); "
                        f"delete one with DELETE /api/sessions/{{id}} and try again")
                self._close(self._sessions.pop(victim.id))
            self._pending += 1

    def _idle_victim(self) -> LiveSession | None:
        now = time.monotonic()
        idle = [s for s in self._sessions.values()
                if not s.pinned and now - s.last_used >= self.evict_idle_after and not s.console_clients()]
        return min(idle, key=lambda s: s.last_used) if idle else None

    def get(self, sid: str) -> LiveSession:
        with self._lock:
            live = self._sessions.get(sid)
            if live is None:
                raise UnknownSession(sid, list(self._sessions))
            live.touch()
            return live

    def peek(self, sid: str) -> LiveSession | None:
        with self._lock:
            return self._sessions.get(sid)

    def list(self) -> list[LiveSession]:
        with self._lock:
            return list(self._sessions.values())

    def delete(self, sid: str) -> None:
        with self._lock:
            live = self._sessions.pop(sid, None)
            if live is None:
                raise UnknownSession(sid, list(self._sessions))
        self._close(live)

    def _close(self, live: LiveSession) -> None:
        self.recordings.stop_session(live.id, "the session was closed")
        for c in (live.watch_console, live.console):
            if c is not None:
                try:
                    c.stop()
                except Exception:  # noqa: BLE001 - a console that fails to stop must not keep the session alive
                    pass
        live.console = live.watch_console = None
        live.loop.stop()

    def close(self) -> None:
        """Stop every session, loop and console."""
        with self._lock:
            sessions, self._sessions = list(self._sessions.values()), {}
        for live in sessions:
            self._close(live)

    # ------------------------------------------------------------------ operations
    def reset(self, live: LiveSession) -> None:
        """Back to the session's configured start (scene, overrides, master poses)."""
        live.loop.apply(live.reset_command())

    def watch_console(self, live: LiveSession) -> Any:
        """The read-only console of a realtime session, created on first use (None without a factory)."""
        if not live.is_realtime or self.console_factory is None:
            return None
        with self._lock:
            if live.watch_console is None:
                live.watch_console = self.console_factory(live.loop, host=CONSOLE_HOST, port=0, read_only=True,
                                                          scene_choices=None, on_switch_scene=None)
            return live.watch_console

    def switch_scene(self, sid: str, scene_id: str) -> ControlLoop:
        """Move a realtime session to another scene (the console's scene selector)."""
        live = self.get(sid)
        if not live.is_realtime:
            raise InputError(f"session {sid!r} is not realtime; it has no console to switch")
        base = load_scene(scene_id)
        loop = start_loop(base, True, self.control_process)
        self.recordings.stop_session(sid, f"the session switched to scene {scene_id!r}")
        old = live.loop
        with self._lock:
            live.base, live.loop, live.overrides = base, loop, {}
            watch = live.watch_console
        old.stop()
        if watch is not None:
            watch.attach(loop)
        return loop

    # ------------------------------------------------------------------ share links
    def store_link(self, config: dict[str, Any]) -> str:
        """A short code for ``config`` (the same code for the same configuration)."""
        code = _short(config)
        with self._lock:
            self._links[code] = config
            self._links.move_to_end(code)
            while len(self._links) > MAX_LINKS:
                self._links.popitem(last=False)
        return code

    def link(self, code: str) -> dict[str, Any] | None:
        with self._lock:
            return self._links.get(code)


class SessionRecordings:
    """One session's recordings for its console: start, stop, the latest (``RecordingStore``)."""

    def __init__(self, store: RecordingStore, session_id: str, live: Callable[[], LiveSession]):
        self.store, self.session_id, self._live = store, session_id, live

    def start(self, rate_hz: float | None = None) -> dict:
        return self.store.start(self._live(), rate_hz)

    def stop(self, rid: str) -> dict:
        return self.store.stop(self.session_id, rid)

    def latest(self) -> dict | None:
        """The session's newest recording (None: none yet)."""
        items = self.store.list(self.session_id)
        return items[-1] if items else None
