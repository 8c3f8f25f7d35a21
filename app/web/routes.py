"""The HTTP API: scenes and live sessions under /api (JSON, SI units), docs at /docs.

Reading (state, lists, the stream) needs nothing; changing a session needs its
operator token, sent as the header ``X-Operator-Token: <token>`` (or
``Authorization: Bearer <token>``, or ``?token=``). ``POST /api/sessions``
returns it, with the session's console, watch and share links
(see app/api_links.py).
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, FastAPI, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt

from .api_config import MasterPose, Overrides, Params
from .api_errors import ApiError, FiniteJSONResponse, finite, install_error_handlers
from .registry import LiveSession, Registry
from .scene import DEFAULT_SCENE, load_scene, scene_ids
from .session import MAX_STEPS_PER_CALL

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"
MAX_STREAM_RATE = 60.0
TOKEN_HELP = ("the operator token returned by POST /api/sessions, as the header X-Operator-Token "
              "(or Authorization: Bearer TOKEN, or ?token=TOKEN)")


# ------------------------------------------------------------------ bodies
class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CreateSession(Strict):
    scene: str = Field(DEFAULT_SCENE, description="scene id (GET /api/scenes)")
    overrides: Overrides = Field(default_factory=Overrides)
    realtime: StrictBool = Field(True, description="false: the session moves only when stepped")


class Clutch(Strict):
    engaged: StrictBool


class ConstraintToggle(Strict):
    enabled: StrictBool


class Step(Strict):
    steps: Annotated[StrictInt, Field(ge=1, le=MAX_STEPS_PER_CALL)] = 1


# ------------------------------------------------------------------ helpers
def registry_of(request: Request) -> Registry:
    return request.app.state.registry


def base_url(request: Request) -> str:
    return str(request.base_url).rstrip("/")


def session_links(request: Request, registry: Registry, live: LiveSession, token: bool = False) -> dict:
    """Public links of a session; with ``token`` also the operator console link."""
    base = base_url(request)
    code = registry.store_link(live.configuration())
    out = {
        "watch_url": f"{base}/watch/{live.id}",
        "share_url": f"{base}/d/{code}",
        "state_url": f"{base}/api/sessions/{live.id}/state",
    }
    if token:
        out["console_url"] = f"{base}/operate/{live.id}?token={live.token}"
    return out


def describe(request: Request, registry: Registry, live: LiveSession) -> dict:
    out = {
        "id": live.id, "scene": live.scene_id, "title": live.session.scene.title, "realtime": live.is_realtime,
        "origin": live.origin, "pinned": live.pinned, "created": live.created,
        "has_console": live.console is not None, **session_links(request, registry, live),
    }
    if live.realtime is not None:
        out["stats"] = live.realtime.stats()
    return out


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


def scene_info(scene_id: str) -> dict:
    sc = load_scene(scene_id)
    return {
        "id": sc.id, "title": sc.title, "description": " ".join(sc.description.split()),
        "robots": [{"name": r.name, "model": r.model, "base": r.base.model_dump()} for r in sc.robots],
        "masters": [{"name": m.name, "robot": m.robot, "motion_scale": m.motion_scale} for m in sc.masters],
        "constraints": [{"id": c.id, "kind": c.kind, "robots": c.robots, "d_safe": c.d_safe, "enabled": c.enabled}
                        for c in sc.constraints],
        "params": {**sc.controller.model_dump(include={"alpha", "beta", "eta", "eta_d", "dt", "solver"}),
                   **sc.impedance.model_dump()},
        "picture_url": f"/api/scenes/{sc.id}/picture.svg",
        "demo_url": f"/demo/{sc.id}",
    }


def _known_master(live: LiveSession, name: str) -> None:
    names = list(live.session.masters)
    if name not in names:
        raise ApiError(404, f"unknown master {name!r} in session {live.id!r}", "name", names)


def _known_constraint(live: LiveSession, cid: str) -> None:
    ids = list(live.session.constraint_kinds)
    if cid not in ids:
        raise ApiError(404, f"unknown constraint {cid!r} in session {live.id!r}", "cid", ids)


# ------------------------------------------------------------------ routes
router = APIRouter(prefix="/api")


@router.get("/scenes", summary="The scenes: id, title, description, robots, masters, constraints")
def list_scenes() -> list[dict]:
    return [scene_info(s) for s in scene_ids()]


@router.get("/scenes/{scene_id}", summary="One scene")
def get_scene(scene_id: str) -> dict:
    if scene_id not in scene_ids():
        raise ApiError(404, f"unknown scene {scene_id!r}", "scene_id", scene_ids())
    return scene_info(scene_id)


@router.get("/scenes/{scene_id}/picture.svg", summary="A drawing of the scene at its start (SVG)",
            response_class=Response)
def scene_picture(scene_id: str) -> Response:
    from .api_pictures import scene_svg

    if scene_id not in scene_ids():
        raise ApiError(404, f"unknown scene {scene_id!r}", "scene_id", scene_ids())
    return Response(scene_svg(scene_id), media_type="image/svg+xml",
                    headers={"Cache-Control": "public, max-age=300"})


@router.post("/sessions", status_code=201, summary="Create a session",
             description="Returns its id, operator token and links: console_url (operator, carries the token), "
             "watch_url (read-only), share_url (a short link that opens a new session in this configuration).")
def create_session(body: CreateSession, request: Request) -> dict:
    reg = registry_of(request)
    live = reg.create(body.scene, body.overrides.normalized(), realtime=body.realtime, origin="api")
    return {"id": live.id, "scene": live.scene_id, "realtime": live.is_realtime, "token": live.token,
            **session_links(request, reg, live, token=True)}


@router.get("/sessions", summary="The live sessions (no tokens)")
def list_sessions(request: Request) -> list[dict]:
    reg = registry_of(request)
    return [describe(request, reg, s) for s in reg.list()]


@router.get("/sessions/{id}", summary="One session (no token)")
def get_session(live: Live, request: Request) -> dict:
    return describe(request, registry_of(request), live)


@router.delete("/sessions/{id}", summary="Stop and remove a session (operator)")
def delete_session(live: Operator, request: Request) -> dict:
    if live.pinned:
        raise ApiError(409, f"session {live.id!r} is the server's start-up session and cannot be deleted", "id",
                       [s.id for s in registry_of(request).list() if not s.pinned])
    registry_of(request).delete(live.id)
    return {"deleted": live.id}


@router.get("/sessions/{id}/state", summary="The session's snapshot",
            description="Robots (q, tip, desired pose, tracking error), masters (pose, clutch, force), constraints "
            "(distance, safe distance, violation), solver status and time, parameters, time. SI units; *_mm fields.")
def get_state(live: Live) -> dict:
    return live.state()


@router.put("/sessions/{id}/masters/{name}/pose", summary="Set a master's pose (operator)")
def put_pose(live: Operator, name: str, body: MasterPose) -> dict:
    _known_master(live, name)
    live.session.set_master_pose(name, body.position, body.wxyz)
    m = live.session.masters[name]
    return {"name": name, "position": m.position.tolist(), "wxyz": m.wxyz.tolist()}


@router.put("/sessions/{id}/masters/{name}/clutch", summary="Press (true) or release (false) a clutch (operator)")
def put_clutch(live: Operator, name: str, body: Clutch) -> dict:
    _known_master(live, name)
    live.session.set_clutch(name, body.engaged)
    return {"name": name, "engaged": body.engaged}


@router.patch("/sessions/{id}/params", summary="Change parameters, any subset, all or nothing (operator)")
def patch_params(live: Operator, body: Params) -> dict:
    given = body.given()
    if not given:
        raise ApiError(422, "params: give at least one parameter", "params", list(Params.model_fields))
    live.session.set_params(**given)
    return live.session.snapshot()["params"] | {"solver": live.session.qp.solver,
                                                "motion_scale": [m.mapping.motion_scale
                                                                 for m in live.session.masters.values()]}


@router.patch("/sessions/{id}/constraints/{cid}", summary="Enable or disable a constraint (operator)")
def patch_constraint(live: Operator, cid: str, body: ConstraintToggle) -> dict:
    _known_constraint(live, cid)
    live.session.set_constraint_enabled(cid, body.enabled)
    return {"id": cid, "enabled": body.enabled}


@router.post("/sessions/{id}/step", summary="Advance a non-realtime session n control periods (operator)")
def step(live: Operator, body: Step) -> dict:
    if live.is_realtime:
        raise ApiError(409, f"session {live.id!r} runs in real time; only a session created with "
                       "realtime: false can be stepped", "realtime", [False])
    live.session.step(body.steps)
    return live.session.snapshot()


@router.post("/sessions/{id}/reset", summary="Back to the session's configured start (operator)")
def reset(live: Operator, request: Request) -> dict:
    registry_of(request).reset(live)
    return live.session.snapshot()


def _realtime_of(live):
    if live.realtime is None:
        raise ApiError(409, f"session {live.id!r} is not realtime", "realtime", [True])
    return live.realtime


@router.post("/sessions/{id}/pause", summary="Pause a realtime session's control loop (operator)")
def pause(live: Operator) -> dict:
    rt = _realtime_of(live)
    rt.pause()
    return rt.stats()


@router.post("/sessions/{id}/resume", summary="Resume a realtime session's control loop (operator)")
def resume(live: Operator) -> dict:
    rt = _realtime_of(live)
    rt.resume()
    return rt.stats()


@router.post("/sessions/{id}/share", summary="A share link for the session's current configuration")
def share(live: Live, request: Request) -> dict:
    from .api_config import overrides_to_query

    config = live.configuration()
    links = session_links(request, registry_of(request), live)
    q = overrides_to_query(config["overrides"])
    return {"share_url": links["share_url"], "configuration": config,
            "demo_url": f"{base_url(request)}/demo/{config['scene']}" + (f"?{q}" if q else "")}


@router.get("/sessions/{id}/stream", summary="Server-sent events: one snapshot per event at `rate` Hz",
            response_class=StreamingResponse)
async def stream(request: Request, id: str,
                 rate: Annotated[float, Query(gt=0.0, le=MAX_STREAM_RATE, allow_inf_nan=False)] = 30.0,
                 count: Annotated[int | None, Query(ge=1)] = None) -> StreamingResponse:
    reg = registry_of(request)
    reg.get(id)  # 404 before the stream starts

    async def events():
        reg.streams += 1
        reg.streams_opened += 1
        try:
            loop = asyncio.get_running_loop()
            next_t, n = loop.time(), 0
            while count is None or n < count:
                live = reg.peek(id)
                if live is None:
                    yield "event: end\ndata: {}\n\n"
                    return
                snap = await run_in_threadpool(live.state)
                yield f"event: state\nid: {n}\ndata: {json.dumps(finite(snap), allow_nan=False)}\n\n"
                n += 1
                next_t += 1.0 / rate
                await asyncio.sleep(max(0.0, next_t - loop.time()))
        finally:
            reg.streams -= 1

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


# ------------------------------------------------------------------ the app
def create_app(registry: Registry) -> FastAPI:
    """The FastAPI application over ``registry`` (the caller owns and closes the registry)."""
    from fastapi.staticfiles import StaticFiles

    from .api_links import router as links_router

    app = FastAPI(title="vfi-teleop", default_response_class=FiniteJSONResponse, docs_url=None,
                  description="Teleoperation of surgical robots in constrained workspaces (vector field "
                  "inequalities). JSON in SI units (m, rad, N, s). " + TOKEN_HELP.capitalize() + " is needed to "
                  "change a session.")
    app.state.registry = registry
    install_error_handlers(app)
    app.include_router(router)
    app.include_router(links_router)
    if STATIC_DIR.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    _offline_docs(app)
    return app


def _offline_docs(app: FastAPI) -> None:
    """Swagger UI at /docs from the files the swagger-ui-bundle package ships (no CDN:
    the console must work without the internet)."""
    from fastapi.openapi.docs import get_swagger_ui_html
    from fastapi.staticfiles import StaticFiles
    from swagger_ui_bundle import swagger_ui_path

    app.mount("/docs-assets", StaticFiles(directory=swagger_ui_path), name="docs-assets")
    # the bundled Swagger UI (4.x) renders OpenAPI 3.0 documents, not 3.1 ones
    app.openapi_version = "3.0.3"

    @app.get("/docs", include_in_schema=False)
    def docs():
        return get_swagger_ui_html(openapi_url=app.openapi_url, title="vfi-teleop API",
                                   swagger_js_url="/docs-assets/swagger-ui-bundle.js",
                                   swagger_css_url="/docs-assets/swagger-ui.css",
                                   swagger_favicon_url="/static/favicon.svg" if (STATIC_DIR / "favicon.svg").exists()
                                   else "/docs-assets/favicon-32x32.png")
