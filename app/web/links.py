"""Links people open in a browser: the landing page, demo and share links, console links.

* ``/demo/{scene}?beta=0.99&disable=shaft_shaft``: a new realtime session in that
  configuration (see ``service.config.QUERY_HELP``), then its operator console.
* ``/d/{code}``: a short link for a stored configuration (``POST /api/sessions/{id}/share``
  or the ``share_url`` of a session); a new session in it, then its console.
* ``/operate/{id}?token=...``: the operator console of a session (403 without the token).
* ``/watch/{id}``: the read-only console of a session (no token; cannot change anything).

Opening a demo or share link never touches anyone else's session.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, RedirectResponse

from ..service.config import QUERY_HELP, overrides_from_query
from ..service.registry import LiveSession
from ..sim.scene import scene_ids
from .deps import STATIC_DIR, TOKEN_HELP, registry_of
from .errors import ApiError

router = APIRouter()


@router.get("/", include_in_schema=False)
def landing() -> FileResponse:
    return FileResponse(STATIC_DIR / "index.html", media_type="text/html")


def _console_redirect(request: Request, console) -> RedirectResponse:
    """Redirect to a console's port on the host the visitor used to reach us."""
    host = request.url.hostname or "127.0.0.1"
    if ":" in host:
        host = f"[{host}]"
    return RedirectResponse(f"{request.url.scheme}://{host}:{console.port}/", status_code=307)


def _open_new(request: Request, scene: str, overrides: dict, origin: str) -> RedirectResponse:
    if scene not in scene_ids():
        raise ApiError(404, f"unknown scene {scene!r}", "scene", scene_ids())
    live = registry_of(request).create(scene, overrides, realtime=True, origin=origin)
    return RedirectResponse(f"/operate/{live.id}?token={live.token}", status_code=303)


@router.get("/demo/{scene}", summary="Open a new realtime session in a configuration, then its console",
            description=f"Query options: {QUERY_HELP}.", tags=["links"])
def demo(scene: str, request: Request) -> RedirectResponse:
    if scene not in scene_ids():
        raise ApiError(404, f"unknown scene {scene!r}", "scene", scene_ids())
    return _open_new(request, scene, overrides_from_query(list(request.query_params.multi_items())), "demo")


@router.get("/d/{code}", summary="Open a short share link: a new session in the stored configuration",
            tags=["links"])
def short_link(code: str, request: Request) -> RedirectResponse:
    config = registry_of(request).link(code)
    if config is None:
        raise ApiError(404, f"unknown or expired share link {code!r}", "code",
                       "a code from a session's share_url (POST /api/sessions/{id}/share)")
    return _open_new(request, config["scene"], config["overrides"], "share")


@router.get("/operate/{id}", summary="The operator console of a session (needs its token)", tags=["links"])
def operate(id: str, request: Request, token: str | None = None) -> RedirectResponse:
    live: LiveSession = registry_of(request).get(id)
    if not live.check_token(token):
        raise ApiError(403, f"operating session {id!r} needs its operator token", "token", TOKEN_HELP)
    if live.console is None:
        raise ApiError(404, f"session {id!r} has no console ("
                       + ("it is not realtime" if not live.is_realtime else "this server runs without consoles")
                       + f"); read its state at /api/sessions/{id}/state", "id", None)
    return _console_redirect(request, live.console)


@router.get("/watch/{id}", summary="The read-only console of a session", tags=["links"])
def watch(id: str, request: Request) -> RedirectResponse:
    reg = registry_of(request)
    live = reg.get(id)
    if not live.is_realtime:
        raise ApiError(409, f"session {id!r} is not realtime and has no console; read its state at "
                       f"/api/sessions/{id}/state or /api/sessions/{id}/stream", "id",
                       [s.id for s in reg.list() if s.is_realtime])
    console = reg.watch_console(live)
    if console is None:
        raise ApiError(404, f"this server runs without consoles; watch session {id!r} at "
                       f"/api/sessions/{id}/stream", "id", None)
    return _console_redirect(request, console)
