"""What the routes share: the registry of the app, the URL prefix, the operator token check,
the new-session budget, a session's public links, description, remote links and state, a scene's
description, and running a websocket's tasks until the first ends."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Coroutine
from pathlib import Path
from typing import Annotated

from fastapi import Depends, Request
from starlette.requests import HTTPConnection

from ..bridge.remote.status import LinkStatus, RemoteLinks
from ..service.registry import LiveSession, Registry
from ..sim.catalog import SceneEntry
from ..sim.robot_spec import describe as describe_robot
from ..sim.scene import CATALOG, load_scene
from .errors import ApiError

STATIC_DIR = Path(__file__).resolve().parents[2] / "static"
TOKEN_HELP = ("the operator token returned by POST /api/sessions, as the header X-Operator-Token "
              "(or Authorization: Bearer TOKEN, or ?token=TOKEN)")


def registry_of(conn: HTTPConnection) -> Registry:
    return conn.app.state.registry


def prefix(conn: HTTPConnection) -> str:
    """The path the app is mounted at behind a reverse proxy (``--root-path``), or ""."""
    return conn.scope.get("root_path", "").rstrip("/")


def base_url(request: Request) -> str:
    """Scheme, host and prefix the client used (``X-Forwarded-Proto`` from a local proxy counts)."""
    return str(request.base_url).rstrip("/")


def console_path(live: LiveSession) -> str:
    """The operator console of a session below the prefix, with its token."""
    return f"/console/{live.id}/?token={live.token}"


def session_links(request: Request, live: LiveSession, token: bool = False) -> dict:
    """Public links of a session; with ``token`` also the operator console link."""
    base = base_url(request)
    code = registry_of(request).store_link(live.configuration())
    out = {
        "watch_url": f"{base}/watch/{live.id}/",
        "share_url": f"{base}/d/{code}",
        "state_url": f"{base}/api/sessions/{live.id}/state",
    }
    if token:
        out["console_url"] = base + console_path(live)
    return out


def describe(request: Request, live: LiveSession) -> dict:
    out = {
        "id": live.id, "scene": live.scene_id, "title": live.scene.title, "realtime": live.is_realtime,
        "origin": live.origin, "pinned": live.pinned, "created": live.created,
        "has_console": live.console is not None, **session_links(request, live),
        "control": live.loop.control().to_json(), "remote": remote_json(live),
    }
    if live.is_realtime:
        out["stats"] = live.loop.stats().to_json()
    return out


def link_statuses(live: LiveSession) -> list[LinkStatus] | None:
    """The session's remote links' statuses now (None: no remote robot); 502 if the links cannot tell."""
    links: RemoteLinks | None = live.remote
    if links is None:
        return None
    try:
        return list(links.statuses())
    except Exception as exc:  # noqa: BLE001 - a link's failure is an answer, not a 500
        raise ApiError(502, f"session {live.id!r}: the remote links gave no status ({type(exc).__name__}: {exc})",
                       "remote") from exc


def remote_json(live: LiveSession) -> list[dict] | None:
    """``remote`` of ``GET /api/sessions/{id}``: one ``LinkStatus.to_json()`` per link, or None."""
    statuses = link_statuses(live)
    return None if statuses is None else [s.to_json() for s in statuses]


def state_json(live: LiveSession) -> dict:
    """A session's snapshot as JSON, with whether its control loop runs (``control``)."""
    return {**live.state().to_json(), "control": live.loop.control().to_json()}


def session_budget(request: Request) -> None:
    """Count a new session against the client's budget (429 past it)."""
    client = request.client.host if request.client else "unknown"
    limit = request.app.state.new_sessions
    wait = limit.take(client)
    if wait is not None:
        raise ApiError(429, f"too many new sessions from {client}: the limit is {limit.budget} a minute",
                       "sessions", f"try again in {wait:.0f} s", headers={"Retry-After": str(max(1, round(wait)))})


def token_of(request: Request) -> str | None:
    tok = request.headers.get("x-operator-token")
    auth = request.headers.get("authorization", "")
    if not tok and auth.lower().startswith("bearer "):
        tok = auth[7:].strip()
    return tok or request.query_params.get("token")


def live_session(request: Request, id: str) -> LiveSession:
    return registry_of(request).get(id)


def operator_session(request: Request, id: str) -> LiveSession:
    """The session, if the request carries its operator token (403 otherwise)."""
    live = registry_of(request).get(id)
    if not live.check_token(token_of(request)):
        raise ApiError(403, f"changing session {id!r} needs its operator token", "token", TOKEN_HELP)
    return live


Live = Annotated[LiveSession, Depends(live_session)]
Operator = Annotated[LiveSession, Depends(operator_session)]
NewSession = Depends(session_budget)


_scene_infos: dict[tuple[str, str], tuple[SceneEntry, dict]] = {}
_scene_infos_lock = threading.Lock()


def scene_info(scene_id: str, root: str = "") -> dict:
    """A scene as the API lists it (see ``entry_info``)."""
    return entry_info(CATALOG.entry(scene_id), root)


def entry_info(e: SceneEntry, root: str = "") -> dict:
    """A catalog entry as the API lists it; an unavailable one with ``available: false``, its
    problem and how to make it available (``install``), and nothing that would need it loaded.
    ``root``: the server's path prefix (``--root-path``) for the links. Kept per entry (the
    catalog makes a new entry when its file changes), so a listing does not parse every scene
    file again; callers must not change what it returns."""
    key = (e.id, root)
    with _scene_infos_lock:
        hit = _scene_infos.get(key)
    if hit is not None and hit[0] == e:
        return hit[1]
    info = _entry_info(e, root)
    with _scene_infos_lock:
        _scene_infos[key] = (e, info)
    return info


def _entry_info(e: SceneEntry, root: str) -> dict:
    head = {"available": e.available, "problem": e.problem, "install": e.install or None}
    if not e.available:
        return {"id": e.id, "title": e.title, "description": e.description, **head, "robots": [], "masters": [],
                "constraints": [], "params": {}, "picture_url": None, "demo_url": None}
    sc = load_scene(e.id)
    return {
        "id": sc.id, "title": sc.title, "description": " ".join(sc.description.split()), **head,
        "robots": [describe_robot(r) for r in sc.robots],
        "masters": [{"name": m.name, "robot": m.robot, "motion_scale": m.motion_scale} for m in sc.masters],
        "constraints": [{"id": c.id, "kind": c.kind, "robots": c.robots, "d_safe": c.d_safe, "enabled": c.enabled}
                        for c in sc.constraints],
        "params": {**sc.controller.model_dump(include={"alpha", "beta", "eta", "eta_d", "dt", "solver"}),
                   **sc.impedance.model_dump()},
        "picture_url": f"{root}/api/scenes/{sc.id}/picture.svg",
        "demo_url": f"{root}/demo/{sc.id}",
    }


async def until_first_ends(*coroutines: Coroutine) -> None:
    """Run the coroutines (a websocket's directions) until one of them ends; cancel the others."""
    tasks = [asyncio.create_task(c) for c in coroutines]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
