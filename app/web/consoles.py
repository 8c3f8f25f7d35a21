"""The consoles on the API's port: ``/console/{id}/`` (operator) and ``/watch/{id}/`` (read-only).

Each realtime session's console is a viser server listening on loopback only; this module
relays to it the viser client's page and its websocket, so a browser needs one port, the
API's (through an SSH tunnel, a container port or a reverse proxy alike).

* The operator page needs the session's token: ``?token=`` on the first load, which sets an
  HttpOnly, SameSite=Strict cookie scoped to the console's path. The viser client opens its
  websocket at the page's path without the trailing slash (``/console/{id}``), so the cookie's
  path is that, which covers the page, its assets and the socket and nothing else. The
  socket also takes ``?token=`` or ``X-Operator-Token`` (scripts). Without a valid token:
  403 and a page saying how to get access.
* The watch page needs nothing and can change nothing: the relay asks the console about
  every message a browser sends (``admit``), and a watch console passes only the viewer's
  camera. A message that does not validate closes the connection (1008, with the reason).
* Each relayed socket may pass at most ``MESSAGE_RATE`` messages a second (a browser sends
  at most ~50: camera and widgets are throttled); the rest are dropped.
"""

from __future__ import annotations

import logging
from html import escape

import httpx
import websockets
from fastapi import APIRouter, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from starlette.requests import HTTPConnection

from ..service.registry import LiveSession, OnDemandConsole
from .deps import prefix, registry_of, until_first_ends
from .errors import ApiError
from .limits import TokenBucket

router = APIRouter()
log = logging.getLogger("vfi_teleop.api")

COOKIE = "vfi_operator_token"
MESSAGE_RATE = 200.0  # messages / s per socket, browser -> console
MESSAGE_BURST = 400
UPSTREAM_TIMEOUT = 10.0  # s


def console_of(live: LiveSession, console) -> object:
    """``console`` (the session's operator or watch console), or a 404/409 saying why there is none."""
    if console is not None:
        return console
    if not live.is_realtime:
        raise ApiError(409, f"session {live.id!r} is not realtime and has no console; read its state at "
                       f"/api/sessions/{live.id}/state or /api/sessions/{live.id}/stream", "id", None)
    raise ApiError(404, f"session {live.id!r} has no console (this server runs without consoles); read its "
                   f"state at /api/sessions/{live.id}/state", "id", None)


async def built(console):
    """``console`` itself: an operator console built on demand is built now, off the event loop
    (503 saying why if it cannot start)."""
    if not isinstance(console, OnDemandConsole):
        return console
    try:
        return await run_in_threadpool(console.get)
    except Exception as exc:  # noqa: BLE001 - a console that cannot start (no port, a broken mesh)
        log.warning("a console did not start: %s: %s", type(exc).__name__, exc)
        raise ApiError(503, f"the console could not start ({type(exc).__name__}: {exc}); the session runs: "
                       "read its state through the API, or try again", "console", None) from None


def _token(conn: HTTPConnection) -> str | None:
    return conn.query_params.get("token") or conn.cookies.get(COOKIE) or conn.headers.get("x-operator-token")


def denied_page(conn: HTTPConnection, sid: str) -> HTMLResponse:
    """403: what the operator console needs, where to get it, and the read-only view."""
    root = escape(prefix(conn))
    sid = escape(sid)
    body = f"""<!doctype html><html lang="en"><head><meta charset="utf-8"><title>Operator access needed</title>
<style>body{{font-family:system-ui,sans-serif;max-width:44em;margin:3em auto;line-height:1.5}}</style></head>
<body><h1>This console needs the session's operator link</h1>
<p>Operating session <code>{sid}</code> moves its robots, so it needs the session's operator token.
Open the operator link, which ends in <code>?token=...</code>: <code>vfi-teleop serve</code> prints it for
the start-up session, and <code>POST {root}/api/sessions</code> returns it as <code>console_url</code>.
A link from the <a href="{root}/">landing page</a> opens a new session of your own.</p>
<p>To look without changing anything, open the read-only view:
<a href="{root}/watch/{sid}/">{root}/watch/{sid}/</a>.</p></body></html>"""
    return HTMLResponse(body, status_code=403, headers={"Cache-Control": "no-store"})


def _slash(request: Request, path: str) -> RedirectResponse:
    query = f"?{request.url.query}" if request.url.query else ""
    return RedirectResponse(f"{prefix(request)}{path}/{query}", status_code=307)


async def _page(console, path: str, request: Request) -> Response:
    """The viser client's page or asset ``path`` from the console's own server."""
    url = f"http://{console.host}:{console.port}/{path}"
    headers = {"accept-encoding": request.headers.get("accept-encoding", "identity")}
    try:
        async with (httpx.AsyncClient(timeout=UPSTREAM_TIMEOUT) as client,
                    client.stream("GET", url, headers=headers) as r):
            body = b"".join([chunk async for chunk in r.aiter_raw()])
    except httpx.HTTPError as exc:
        raise ApiError(503, f"the console did not answer ({type(exc).__name__}); try again", "console", None) from None
    keep = {k: r.headers[k] for k in ("content-type", "content-encoding") if k in r.headers}
    return Response(body, status_code=r.status_code,
                    headers={**keep, "Cache-Control": "no-store", "Referrer-Policy": "no-referrer"})


# ------------------------------------------------------------------ operator
@router.get("/console/{id}", include_in_schema=False)
def console_slash(id: str, request: Request) -> RedirectResponse:
    return _slash(request, f"/console/{id}")


@router.get("/console/{id}/{path:path}", summary="The operator console of a session (needs its token)",
            tags=["links"], response_class=HTMLResponse)
async def console_page(id: str, path: str, request: Request) -> Response:
    live = registry_of(request).get(id)
    console = console_of(live, live.console)
    token = request.query_params.get("token")
    if not live.check_token(_token(request)):
        return denied_page(request, id)
    response = await _page(await built(console), path, request)
    if token:
        response.set_cookie(COOKIE, token, path=f"{prefix(request)}/console/{id}", httponly=True, samesite="strict",
                            secure=request.url.scheme == "https")
    return response


@router.websocket("/console/{id}")
@router.websocket("/console/{id}/")
async def console_socket(websocket: WebSocket, id: str) -> None:
    live = registry_of(websocket).peek(id)
    if live is None or live.console is None or not live.check_token(_token(websocket)):
        await websocket.send_denial_response(denied_page(websocket, id))
        return
    live.touch()
    try:
        console = await built(live.console)
    except ApiError as exc:
        await websocket.send_denial_response(HTMLResponse(escape(exc.error), status_code=exc.status))
        return
    await relay(websocket, console)


# ------------------------------------------------------------------ watch
@router.get("/watch/{id}", include_in_schema=False)
def watch_slash(id: str, request: Request) -> RedirectResponse:
    registry_of(request).get(id)  # 404 for an unknown session
    return _slash(request, f"/watch/{id}")


@router.get("/watch/{id}/{path:path}", summary="The read-only console of a session", tags=["links"],
            response_class=HTMLResponse)
async def watch_page(id: str, path: str, request: Request) -> Response:
    reg = registry_of(request)
    live = reg.get(id)
    console = await run_in_threadpool(reg.watch_console, live)  # built on first use: not on the event loop
    return await _page(console_of(live, console), path, request)


@router.websocket("/watch/{id}")
@router.websocket("/watch/{id}/")
async def watch_socket(websocket: WebSocket, id: str) -> None:
    reg = registry_of(websocket)
    live = reg.peek(id)
    console = await run_in_threadpool(reg.watch_console, live) if live is not None else None
    if console is None:
        await websocket.send_denial_response(HTMLResponse("no such console", status_code=404))
        return
    await relay(websocket, console)


# ------------------------------------------------------------------ the relay
async def relay(ws: WebSocket, console) -> None:
    """Join the browser's socket ``ws`` to the console's own server until either side closes;
    every message the browser sends goes through ``console.admit``."""
    try:
        upstream = await websockets.connect(f"ws://{console.host}:{console.port}/",
                                            subprotocols=ws.scope.get("subprotocols") or None, max_size=None,
                                            compression=None, ping_interval=None, open_timeout=UPSTREAM_TIMEOUT,
                                            close_timeout=1.0)
    except (OSError, TimeoutError, websockets.exceptions.WebSocketException):
        await ws.send_denial_response(HTMLResponse("the console is not available; try again", status_code=503))
        return
    await ws.accept(subprotocol=upstream.subprotocol)

    async def down() -> None:  # console -> browser: everything
        async for data in upstream:
            if isinstance(data, bytes):
                await ws.send_bytes(data)
            else:
                await ws.send_text(data)

    async def up() -> None:  # browser -> console: what the console admits
        budget = TokenBucket(MESSAGE_RATE, MESSAGE_BURST)
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                return
            raw = msg.get("bytes") if msg.get("bytes") is not None else msg.get("text", "")
            forward, reason = console.admit(raw)
            if reason is not None:
                await ws.close(1008, reason)
                return
            if forward and budget.take():
                await upstream.send(raw)

    try:
        await until_first_ends(down(), up())
    finally:
        await upstream.close()
        try:
            await ws.close()
        except Exception:  # noqa: BLE001 - the browser closed it already
            pass
