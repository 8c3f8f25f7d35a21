"""Live sessions of one server: create, list, get, delete; operator tokens; share links.

Each live session is a control loop (``app.runtime``) on one scene: stepped on request, or
in real time in a thread or a process of its own. A realtime session gets an operator
console when the registry has a console factory, and lazily, on the first watch request, a
read-only watch console. Consoles listen on ``CONSOLE_HOST`` (loopback) only: browsers reach
them through the web server, which checks the operator token and relays each websocket.
Every session has an operator token (``secrets.token_urlsafe(16)``) needed to change it;
reading its state needs none. The number of live sessions is bounded;
past the bound ``create`` raises SessionLimitError (unless an idle session can be evicted).
With an ``Admission`` (``serve`` gives one) realtime sessions are also bounded by what the
machine holds on time (``admission``): past that ``create`` and ``switch_scene`` raise
CapacityError, and a stepped session can still be created.

The operator console is built on first use (``OnDemandConsole``: the console page, its socket,
or any attribute of it), not with the session: a console nobody has opened neither renders nor
holds a viser server, and creating a session costs its control loop only. A console, operator
or watch, that has had no browser for ``UNWATCHED_AFTER`` s is stopped (``release_unwatched``,
every ``RELEASE_PERIOD`` s) and built again when next opened.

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
from .admission import FALLBACK_MAX_SESSIONS, Admission, Capacity, CapacityError
from .config import check_overrides, current_overrides, scene_with_overrides
from .recordings import RecordingStore

MAX_LINKS = 10_000
EVICT_IDLE_AFTER = 900.0
"""s: past the session limit, a non-pinned session unused for this long (and with no
console clients, when the console can tell) is closed to make room."""

CONSOLE_HOST = "127.0.0.1"
UNWATCHED_AFTER = 120.0  # s without a browser before a console stops rendering (built again when opened)
RELEASE_PERIOD = 5.0  # s between two looks for unwatched consoles

DEVICE_LINK = "../../device/{id}/{name}?token={token}"
"""A master's gamepad page, relative to its operator console's page (``/console/{id}/``)."""

ConsoleFactory = Callable[..., Any]
"""(loop, host=, port=, read_only=, scene_choices=, on_switch_scene=, recordings=, device_link=, remote=) -> a
console (``remote()``: the session's remote links, or None) with
``host`` and ``port`` (where it listens), ``admit(raw) -> (pass on, reason to close or None)``
for each message a browser sends, ``attach(loop)``, ``client_count()`` and ``stop()``."""


class SessionLimitError(RuntimeError):
    """Too many live sessions."""


class OnDemandConsole:
    """A session's operator console, built by ``build()`` on first use: ``get()``, or any
    attribute of the console (``host``, ``port``, ``admit`` ...). Until then it has no clients
    and stopping it does nothing; once stopped it is never built again. Build it off the event
    loop (``get`` in a worker thread): it takes a viser server and the scene's meshes."""

    def __init__(self, build: Callable[[], Any]):
        self._build = build
        self._console: Any = None
        self._stopped = False
        self._watched = time.monotonic()  # the last time it was opened or had a browser
        self._lock = threading.Lock()

    @property
    def built(self) -> bool:
        return self._console is not None

    def get(self) -> Any:
        """The console, built now if it was not (RuntimeError once stopped unbuilt)."""
        with self._lock:
            if self._console is None:
                if self._stopped:
                    raise RuntimeError("the session's console was stopped with its session")
                self._console = self._build()
            self._watched = time.monotonic()
            return self._console

    def client_count(self) -> int:
        console = self._console
        return console.client_count() if console is not None else 0

    def release_if_unwatched(self, after: float) -> bool:
        """Stop the console if it has had no browser for ``after`` s (it is built again when
        next opened); whether it did."""
        with self._lock:
            console, now = self._console, time.monotonic()
            if console is None or self._stopped:
                return False
            if console.client_count():
                self._watched = now
                return False
            if now - self._watched < after:
                return False
            self._console = None
        console.stop()
        return True

    def stop(self) -> None:
        with self._lock:
            self._stopped = True
            console = self._console
        if console is not None:
            console.stop()

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("_build", "_console", "_stopped", "_watched", "_lock"):
            raise AttributeError(name)
        return getattr(self.get(), name)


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
    console: Any = None  # an OnDemandConsole (realtime sessions of a registry with a console factory)
    watch_console: OnDemandConsole | None = None  # the read-only one of the watch link
    remote: Any = None  # the remote arms' and masters' links (app.bridge.remote.status.RemoteLinks), or None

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

    def __init__(self, console_factory: ConsoleFactory | None = None, max_sessions: int = FALLBACK_MAX_SESSIONS,
                 evict_idle_after: float = EVICT_IDLE_AFTER, control_process: bool = False,
                 recordings: RecordingStore | None = None, admission: Admission | None = None):
        self.console_factory = console_factory
        self.recordings = recordings if recordings is not None else RecordingStore()
        self.control_process = control_process  # realtime loops in processes of their own
        self.max_sessions = max_sessions
        self.evict_idle_after = evict_idle_after
        self.admission = admission  # None: realtime sessions are bounded by max_sessions only
        self._lock = threading.RLock()
        self._sessions: dict[str, LiveSession] = {}
        self._pending = 0
        self._pending_realtime: list[str] = []  # scene ids of realtime sessions being created
        self._links: OrderedDict[str, dict] = OrderedDict()
        self._release = threading.Event()  # set: the registry closed
        if console_factory is not None:
            threading.Thread(target=self._release_loop, name="console-release", daemon=True).start()
        self.streams = 0  # open state streams (for tests and stats)
        self.streams_opened = 0  # state streams ever opened

    # ------------------------------------------------------------------ sessions
    def create(self, scene_id: str, overrides: dict[str, Any] | None = None, realtime: bool = True,
               pinned: bool = False, origin: str = "api", session_id: str | None = None) -> LiveSession:
        """A new live session on ``scene_id`` with normalised ``overrides`` (see config).

        Raises SceneError (unknown scene), InputError (bad override), SessionLimitError or
        (realtime) CapacityError; nothing is registered, evicted or left running when it raises."""
        overrides = dict(overrides or {})
        base = load_scene(scene_id)
        check_overrides(base, overrides)
        scene = scene_with_overrides(base, overrides)
        start = commands.reset(scene, overrides.get("masters"))
        victims = self._reserve(realtime, scene.id)
        for victim in victims:
            self._close(victim)
        loop = None
        try:
            loop = start_loop(scene, realtime, self.control_process, [start])
            sid = session_id or secrets.token_hex(4)
            live = LiveSession(sid, base, loop, secrets.token_urlsafe(16), overrides, origin, pinned)
            if realtime and self.console_factory is not None:
                live.console = OnDemandConsole(lambda: self._operator_console(live))
                live.watch_console = OnDemandConsole(lambda: self.console_factory(
                    live.loop, host=CONSOLE_HOST, port=0, read_only=True, scene_choices=None, on_switch_scene=None,
                    remote=lambda: live.remote))
        except BaseException:
            if loop is not None:
                loop.stop()
            self._unreserve(realtime, scene.id)
            raise
        with self._lock:
            self._unreserve(realtime, scene.id)
            self._sessions[sid] = live
        return live

    def _operator_console(self, live: LiveSession) -> Any:
        """Build the operator console of ``live`` on its current loop (a switch may have replaced it)."""
        sid, token = live.id, live.token
        return self.console_factory(
            live.loop, host=CONSOLE_HOST, port=0, read_only=False, scene_choices=scene_ids(),
            on_switch_scene=lambda new_scene: self.switch_scene(sid, new_scene),
            recordings=SessionRecordings(self.recordings, sid, lambda: self.get(sid)),
            device_link=lambda name: DEVICE_LINK.format(id=sid, name=name, token=token), remote=lambda: live.remote)

    def _reserve(self, realtime: bool, scene_id: str) -> list[LiveSession]:
        """Count a session being created (SessionLimitError or CapacityError if there is no
        room); the idle sessions to close for it, already unregistered."""
        with self._lock:
            victims = []
            if len(self._sessions) + self._pending >= self.max_sessions:
                victim = self._idle_victim()
                if victim is None:
                    raise SessionLimitError(
                        f"too many live sessions (the limit is {self.max_sessions}); "
                        f"delete one with DELETE /api/sessions/{{id}} and try again")
                victims.append(victim)
            if realtime and not self._capacity(scene_id, exclude=victims).admits_realtime:
                victim = self._idle_victim(realtime=True, exclude=victims)
                if victim is None or not self._capacity(scene_id, exclude=[*victims, victim]).admits_realtime:
                    raise CapacityError(self._capacity(scene_id, exclude=victims))
                victims.append(victim)
            for v in victims:
                self._sessions.pop(v.id)
            self._pending += 1
            if realtime:
                self._pending_realtime.append(scene_id)
            return victims

    def _unreserve(self, realtime: bool, scene_id: str) -> None:
        with self._lock:
            self._pending -= 1
            if realtime:
                self._pending_realtime.remove(scene_id)

    def capacity(self, scene_id: str | None = None) -> Capacity:
        """How many realtime sessions run and fit (a new one of ``scene_id``, default the
        default scene), and the live sessions and their bound."""
        from ..sim.scene import DEFAULT_SCENE

        with self._lock:
            return self._capacity(scene_id or DEFAULT_SCENE)

    def _capacity(self, scene_id: str, exclude: list[LiveSession] = ()) -> Capacity:
        skip = {s.id for s in exclude}
        live = [s for s in self._sessions.values() if s.id not in skip]
        sessions = len(live) + self._pending
        realtime = [s for s in live if s.is_realtime]
        if self.admission is None:  # bounded by max_sessions only
            n = len(realtime) + len(self._pending_realtime)
            return Capacity(n, self.max_sessions, sessions, self.max_sessions, "sessions")
        loads = [(s.scene_id, self.admission.meter(s.loop)) for s in realtime]
        pending = [(sid, self.admission.estimate(sid, loads)) for sid in self._pending_realtime]
        return self.admission.capacity(scene_id, loads + pending, 0, sessions, self.max_sessions)

    def _idle_victim(self, realtime: bool = False, exclude: list[LiveSession] = ()) -> LiveSession | None:
        now, skip = time.monotonic(), {s.id for s in exclude}
        idle = [s for s in self._sessions.values()
                if not s.pinned and now - s.last_used >= self.evict_idle_after and not s.console_clients()
                and s.id not in skip and (s.is_realtime or not realtime)]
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
        self._release.set()
        with self._lock:
            sessions, self._sessions = list(self._sessions.values()), {}
        for live in sessions:
            self._close(live)

    # ------------------------------------------------------------------ operations
    def reset(self, live: LiveSession) -> None:
        """Back to the session's configured start (scene, overrides, master poses)."""
        live.loop.apply(live.reset_command())

    def watch_console(self, live: LiveSession) -> Any:
        """The read-only console of a realtime session, built on first use (None without a factory)."""
        return live.watch_console.get() if live.watch_console is not None else None

    def release_unwatched(self, after: float = UNWATCHED_AFTER) -> int:
        """Stop every console that has had no browser for ``after`` s; how many it stopped."""
        n = 0
        for live in self.list():
            for c in (live.console, live.watch_console):
                if isinstance(c, OnDemandConsole):
                    n += c.release_if_unwatched(after)
        return n

    def _release_loop(self) -> None:
        while not self._release.wait(RELEASE_PERIOD):
            try:
                self.release_unwatched()
            except Exception:  # noqa: BLE001 - a console that fails to stop must not end the releasing
                pass

    def switch_scene(self, sid: str, scene_id: str) -> ControlLoop:
        """Move a realtime session to another scene (the console's scene selector); CapacityError
        when the other scene's loop would not fit in place of this one's."""
        live = self.get(sid)
        if not live.is_realtime:
            raise InputError(f"session {sid!r} is not realtime; it has no console to switch")
        base = load_scene(scene_id)
        with self._lock:
            room = self._capacity(base.id, exclude=[live])
        if not room.admits_realtime:
            raise CapacityError(room)
        loop = start_loop(base, True, self.control_process)
        self.recordings.stop_session(sid, f"the session switched to scene {scene_id!r}")
        old = live.loop
        with self._lock:
            live.base, live.loop, live.overrides = base, loop, {}
            watch = live.watch_console
        old.stop()
        if watch is not None and watch.built:  # one built later is built on the new loop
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
