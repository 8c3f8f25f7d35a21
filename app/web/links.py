"""Links people open in a browser: the landing page, demo and share links, operator links.

* ``/demo/{scene}?beta=0.99&disable=shaft_shaft``: a new realtime session in that
  configuration (see ``service.config.QUERY_HELP``), then its operator console.
* ``/d/{code}``: a short link for a stored configuration (``POST /api/sessions/{id}/share``
  or the ``share_url`` of a session); a new session in it, then its console.
* ``/operate/{id}?token=...``: the operator console of a session (403 without the token).

The consoles themselves (``/console/{id}/``, ``/watch/{id}/``) are in ``consoles``. Every link
is a path below the prefix the app is served at (``--root-path``). Opening a demo or share link
never touches anyone else's session; it counts against the client's new-session budget.
"""

from __future__ import annotations

from html import escape

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse

from ..service.config import QUERY_HELP, overrides_from_query
from ..service.registry import LiveSession
from ..sim.scene import scene_ids
from .consoles import console_of
from .deps import STATIC_DIR, TOKEN_HELP, NewSession, console_path, prefix, registry_of
from .errors import ApiError

router = APIRouter()


@router.get("/", include_in_schema=False)
def landing(request: Request) -> HTMLResponse:
    """The landing page; its links are relative to ``<base href>``, the app's prefix."""
    page = (STATIC_DIR / "index.html").read_text(encoding="utf-8")
    base = f'<base href="{escape(prefix(request))}/">'
    return HTMLResponse(page.replace("<head>", "<head>\n" + base, 1))


def _open_new(request: Request, scene: str, overrides: dict, origin: str) -> RedirectResponse:
    if scene not in scene_ids():
        raise ApiError(404, f"unknown scene {scene!r}", "scene", scene_ids())
    live = registry_of(request).create(scene, overrides, realtime=True, origin=origin)
    return RedirectResponse(prefix(request) + console_path(live), status_code=303)


@router.get("/demo/{scene}", summary="Open a new realtime session in a configuration, then its console",
            description=f"Query options: {QUERY_HELP}.", tags=["links"], dependencies=[NewSession])
def demo(scene: str, request: Request) -> RedirectResponse:
    if scene not in scene_ids():
        raise ApiError(404, f"unknown scene {scene!r}", "scene", scene_ids())
    return _open_new(request, scene, overrides_from_query(list(request.query_params.multi_items())), "demo")


@router.get("/d/{code}", summary="Open a short share link: a new session in the stored configuration",
            tags=["links"], dependencies=[NewSession])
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
    console_of(live, live.console)
    return RedirectResponse(prefix(request) + console_path(live), status_code=307)
