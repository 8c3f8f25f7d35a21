"""Live sessions of one server: create, list, get, delete; operator tokens; share links.

Each live session is a Session on one scene, optionally run in real time (a
RealtimeSession with its control thread). A realtime session gets an operator
console (a viser server on its own port) when the registry has a console
factory, and lazily, on the first watch request, a read-only watch console.
Every session has an operator token (``secrets.token_urlsafe(16)``) needed to
change it; reading its state needs none. The number of live sessions is
bounded; past the bound ``create`` raises SessionLimitError (unless an idle
session can be evicted).

Share links are short codes for a configuration ``{"scene", "overrides"}``
stored here; opening one builds a new session with that configuration.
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

from .api_config import check_overrides, current_overrides, scene_with_overrides
from .control_process import ControlProcess, start_control
from .realtime import RealtimeSession
from .scene import Scene, load_scene, scene_ids
from .session import InputError, Session

MAX_SESSIONS = 8
MAX_LINKS = 10_000
EVICT_IDLE_AFTER = 900.0
"""s: past the session limit, a non-pinned session unused for this long (and with no
console clients, when the console can tell) is closed to make room."""

ConsoleFactory = Callable[..., Any]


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
    session: Session
    realtime: RealtimeSession | ControlProcess | None
    token: str
    overrides: dict[str, Any]
    origin: str = "api"
    pinned: bool = False
    created: float = field(default_factory=time.time)
    last_used: float = field(default_factory=time.monotonic)
    console: Any = None
    watch_console: Any = None

    @property
    def scene_id(self) -> str:
        return self.session.scene.id

    @property
    def is_realtime(self) -> bool:
        return self.realtime is not None

    def state(self) -> dict:
        """The latest snapshot (the published one of a realtime session)."""
        return self.realtime.snapshot() if self.realtime is not None else self.session.snapshot()

    def check_token(self, token: str | None) -> bool:
        return bool(token) and hmac.compare_digest(str(token).encode(), self.token.encode())

    def configuration(self) -> dict[str, Any]:
        """The current configuration: scene and what differs from its file (for share links)."""
        return {"scene": self.scene_id, "overrides": current_overrides(self.base, self.state())}

    def touch(self) -> None:
        self.last_used = time.monotonic()

    def console_clients(self) -> int | None:
        """Browser tabs connected to this session's consoles (None: no console to ask)."""
        if self.console is None and self.watch_console is None:
            return None
        n = 0
        for c in (self.console, self.watch_console):
            server = getattr(c, "server", None)
            try:
                n += len(server.get_clients()) if server is not None else 0
            except Exception:  # a console that cannot tell counts as unwatched
                pass
        return n


def _short(config: dict) -> str:
    digest = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).digest()
    return base64.urlsafe_b64encode(digest).decode()[:10]


class Registry:
    """The live sessions of one server."""

    def __init__(self, console_factory: ConsoleFactory | None = None, max_sessions: int = MAX_SESSIONS,
                 host: str = "127.0.0.1", evict_idle_after: float = EVICT_IDLE_AFTER, control_process: bool = False):
        self.console_factory = console_factory
        self.control_process = control_process  # realtime loops in processes of their own (control_process.py)
        self.max_sessions = max_sessions
        self.host = host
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
        """A new live session on ``scene_id`` with normalised ``overrides`` (see api_config).

        Raises SceneError (unknown scene), InputError (bad override) or SessionLimitError;
        nothing is registered or left running when it raises."""
        overrides = dict(overrides or {})
        base = load_scene(scene_id)
        check_overrides(base, overrides)
        scene = scene_with_overrides(base, overrides)
        self._reserve()
        rt = None
        try:
            session = Session(scene)
            self._apply_masters(session, overrides)
            sid = session_id or secrets.token_hex(4)
            live = LiveSession(sid, base, session, None, secrets.token_urlsafe(16), overrides, origin, pinned)
            if realtime:
                rt = live.realtime = start_control(session, self.control_process)
                if self.console_factory is not None:
                    live.console = self.console_factory(
                        rt, host=self.host, port=0, read_only=False, scene_choices=scene_ids(),
                        on_switch_scene=lambda new_scene, _id=sid: self.switch_scene(_id, new_scene))
        except BaseException:
            if rt is not None:
                rt.stop()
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

    @staticmethod
    def _apply_masters(session: Session, overrides: dict[str, Any]) -> None:
        for name, pose in overrides.get("masters", {}).items():
            session.set_master_pose(name, pose["position"], pose["wxyz"])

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

    @staticmethod
    def _close(live: LiveSession) -> None:
        for c in (live.watch_console, live.console):
            if c is not None:
                try:
                    c.stop()
                except Exception:  # a console that fails to stop must not keep the session alive
                    pass
        live.console = live.watch_console = None
        if live.realtime is not None:
            live.realtime.stop()

    def close(self) -> None:
        """Stop every session, thread and console."""
        with self._lock:
            sessions, self._sessions = list(self._sessions.values()), {}
        for live in sessions:
            self._close(live)

    # ------------------------------------------------------------------ operations
    def reset(self, live: LiveSession) -> None:
        """Back to the session's configured start (scene, overrides, master poses)."""
        s = live.session
        with s.lock:
            s.reset()
            self._apply_masters(s, live.overrides)

    def watch_console(self, live: LiveSession) -> Any:
        """The read-only console of a realtime session, created on first use (None without a factory)."""
        if live.realtime is None or self.console_factory is None:
            return None
        with self._lock:
            if live.watch_console is None:
                live.watch_console = self.console_factory(live.realtime, host=self.host, port=0, read_only=True,
                                                          scene_choices=None, on_switch_scene=None)
            return live.watch_console

    def switch_scene(self, sid: str, scene_id: str) -> RealtimeSession | ControlProcess:
        """Move a realtime session to another scene (the console's scene selector)."""
        live = self.get(sid)
        if live.realtime is None:
            raise InputError(f"session {sid!r} is not realtime; it has no console to switch")
        base = load_scene(scene_id)
        rt = start_control(Session(base), self.control_process)
        old = live.realtime
        with self._lock:
            live.base, live.session, live.realtime, live.overrides = base, rt.session, rt, {}
            watch = live.watch_console
        old.stop()
        if watch is not None:
            watch.attach(rt)
        return rt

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
