"""The HTTP API: scenes and live sessions under /api (JSON, SI units), docs at /docs.

Reading (state, lists, the stream) needs nothing; changing a session needs its operator
token, sent as the header ``X-Operator-Token: <token>`` (or ``Authorization: Bearer
<token>``, or ``?token=``). ``POST /api/sessions`` returns it, with the session's console,
watch and share links (``links``). Every change is a command (``app.sim.commands``) given
to the session's control loop.
"""

from __future__ import annotations

import asyncio
import json
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response, StreamingResponse

from ..service.config import overrides_to_query
from ..service.registry import LiveSession
from ..sim import commands
from ..sim.scene import CATALOG, scene_entries, scene_ids
from ..sim.snapshot import Snapshot
from .camera import BOUNDARY, MAX_FPS, MAX_STREAMS
from .deps import (
    Live,
    NewSession,
    Operator,
    base_url,
    describe,
    entry_info,
    prefix,
    registry_of,
    scene_info,
    session_links,
    state_json,
)
from .errors import ApiError, finite
from .models import (
    Alignment,
    Clutch,
    ConstraintEdit,
    CreateSession,
    Jaw,
    Locks,
    MasterPose,
    OperatorPresence,
    Params,
    Registration,
    Step,
)
from .pictures import scene_svg

MAX_STREAM_RATE = 60.0

router = APIRouter(prefix="/api")


def _known_scene(scene_id: str, available: bool = True) -> None:
    """404 for an id the catalog does not know (or, with ``available``, cannot load now)."""
    known = [e.id for e in scene_entries()]
    if scene_id not in known:
        raise ApiError(404, f"unknown scene {scene_id!r}", "scene_id", known)
    if available and scene_id not in scene_ids():
        raise ApiError(404, f"scene {scene_id!r} is unavailable: {CATALOG.entry(scene_id).problem}", "scene_id",
                       scene_ids())


def _known_master(live: LiveSession, name: str) -> None:
    names = [m.name for m in live.scene.masters]
    if name not in names:
        raise ApiError(404, f"unknown master {name!r} in session {live.id!r}", "name", names)


def _known_constraint(live: LiveSession, cid: str) -> None:
    ids = [c.id for c in live.scene.constraints]
    if cid not in ids:
        raise ApiError(404, f"unknown constraint {cid!r} in session {live.id!r}", "cid", ids)


def _realtime(live: LiveSession) -> None:
    if not live.is_realtime:
        raise ApiError(409, f"session {live.id!r} is not realtime", "realtime", [True])


def _params_of(snap: Snapshot) -> dict:
    return snap.params.to_json() | {"solver": snap.solver.name, "motion_scale": [m.motion_scale for m in snap.masters]}


@router.get("/scenes", summary="The scenes: id, title, description, robots, masters, constraints",
            description="Every scene of the server's catalog; one that cannot be loaded now has available: false, "
            "its problem and how to make it available (install).")
def list_scenes(request: Request) -> list[dict]:
    root = prefix(request)
    return [entry_info(e, root) for e in scene_entries() if e.duplicate_of is None]


@router.get("/scenes/{scene_id}", summary="One scene")
def get_scene(scene_id: str, request: Request) -> dict:
    _known_scene(scene_id, available=False)
    return scene_info(scene_id, prefix(request))


@router.get("/scenes/{scene_id}/picture.svg", summary="A drawing of the scene at its start (SVG)",
            response_class=Response)
def scene_picture(scene_id: str) -> Response:
    _known_scene(scene_id)
    return Response(scene_svg(scene_id), media_type="image/svg+xml", headers={"Cache-Control": "public, max-age=300"})


@router.get("/capacity", summary="How many realtime sessions run and how many this server holds on time",
            description="realtime: realtime sessions live; fits: how many this server holds on time (the load "
            "rule, or --max-realtime); sessions and max_sessions: live sessions of any kind and their bound; "
            "admits_realtime, admits_stepped: whether POST /api/sessions would admit one now; the load rule's "
            "budget, load and estimate for a new session (cores). scene: the scene of the new session (default "
            "the default scene).")
def capacity(request: Request, scene: str | None = None) -> dict:
    if scene is not None:
        _known_scene(scene)
    return registry_of(request).capacity(scene).to_json()


@router.post("/sessions", status_code=201, summary="Create a session", dependencies=[NewSession],
             description="Returns its id, operator token and links: console_url (operator, carries the token), "
             "watch_url (read-only), share_url (a short link that opens a new session in this configuration). "
             "New sessions per client address are limited (429 past the budget, 30 a minute by default). A "
             "realtime session past what the server holds on time is refused with 503, saying how many run and "
             "fit (GET /api/capacity); a stepped one (realtime: false) may still be possible.")
def create_session(body: CreateSession, request: Request) -> dict:
    live = registry_of(request).create(body.scene, body.overrides.normalized(), realtime=body.realtime, origin="api")
    return {"id": live.id, "scene": live.scene_id, "realtime": live.is_realtime, "token": live.token,
            **session_links(request, live, token=True)}


@router.get("/sessions", summary="The live sessions (no tokens)")
def list_sessions(request: Request) -> list[dict]:
    return [describe(request, s) for s in registry_of(request).list()]


@router.get("/sessions/{id}", summary="One session (no token)",
            description="Its scene, links, control loop, and remote: per remote arm and master (a session whose "
            "robots are real CRTK arms) its transport, namespace, operating_state, homed, rate_hz, age_s, holding "
            "(why it holds), setpoint (the last servo_jp sent) and force_saturated; null without remote robots.")
def get_session(live: Live, request: Request) -> dict:
    return describe(request, live)


@router.delete("/sessions/{id}", summary="Stop and remove a session (operator)")
def delete_session(live: Operator, request: Request) -> dict:
    reg = registry_of(request)
    if live.pinned:
        raise ApiError(409, f"session {live.id!r} is the server's start-up session and cannot be deleted", "id",
                       [s.id for s in reg.list() if not s.pinned])
    reg.delete(live.id)
    return {"deleted": live.id}


@router.get("/sessions/{id}/state", summary="The session's snapshot",
            description="Robots (q, tip, desired pose, tracking error), masters (pose, clutch, force), constraints "
            "(distance, safe distance, violation), solver status and time, parameters, time; control: whether "
            "the control loop runs (running, restarting, failed), its restarts and last error. SI units; *_mm "
            "fields. While the loop restarts or has failed, commands get 503.")
def get_state(live: Live) -> dict:
    return state_json(live)


@router.get("/sessions/{id}/camera.jpg", summary="The endoscope image now (JPEG)", response_class=Response,
            description="What the scene's [camera] sees at the session's state, at its resolution (OpenCV's "
            "image: x right, y down; its CameraInfo in X-Camera-Info, JSON). eye: left (default), or right of a "
            "stereo camera (one with a baseline). 404 for a scene without a camera, 503 (saying what to install) "
            "on a machine that cannot render.")
def camera_jpg(live: Live, request: Request, eye: str = "left") -> Response:
    image, info = request.app.state.cameras.jpeg(live, eye)
    return Response(image, media_type="image/jpeg", headers={"Cache-Control": "no-store",
                                                             "X-Camera-Info": json.dumps(info.to_json())})


@router.get("/sessions/{id}/camera.mjpeg", summary="The endoscope images as a stream (MJPEG)",
            response_class=StreamingResponse,
            description="multipart/x-mixed-replace of JPEGs (an <img> shows it): the session's image at fps frames a "
            f"second, in (0, {MAX_FPS:g}] (default {MAX_FPS:g}; more gets 422), eye as camera.jpg's; at most "
            f"{MAX_STREAMS} streams at once (503 beyond). count: that many frames, then the end (default: no "
            "end). Errors as camera.jpg's, as JSON before the first frame; the stream ends when the session closes.")
def camera_mjpeg(live: Live, request: Request, eye: str = "left",
                 fps: Annotated[float, Query(gt=0.0, le=MAX_FPS, allow_inf_nan=False)] = MAX_FPS,
                 count: Annotated[int | None, Query(ge=1)] = None) -> StreamingResponse:
    reg = registry_of(request)
    parts = request.app.state.cameras.stream(live, eye, fps, lambda: reg.peek(live.id) is live, count)
    return StreamingResponse(parts, media_type=f"multipart/x-mixed-replace; boundary={BOUNDARY}",
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})


@router.put("/sessions/{id}/masters/{name}/pose", summary="Set a master's pose (operator)")
def put_pose(live: Operator, name: str, body: MasterPose) -> dict:
    _known_master(live, name)
    c = commands.master_pose(live.scene, name, body.position, body.wxyz)
    live.loop.apply(c)
    return {"name": name, "position": list(c.position), "wxyz": list(c.wxyz)}


@router.put("/sessions/{id}/masters/{name}/clutch", summary="Press (true) or release (false) a clutch (operator)")
def put_clutch(live: Operator, name: str, body: Clutch) -> dict:
    _known_master(live, name)
    live.loop.set_clutch(name, body.engaged)
    return {"name": name, "engaged": body.engaged}


@router.put("/sessions/{id}/masters/{name}/jaw", summary="Set a master's jaw command (operator)",
            description="angle: the jaw opening, within the jaw joint's limits (rad; m for a prismatic gripper). "
            "The jaw moves to it at the scene's jaw_rate while the master follows. Returns the command and the jaw "
            "now.")
def put_jaw(live: Operator, name: str, body: Jaw) -> dict:
    _known_master(live, name)
    live.loop.apply(commands.jaw(live.loop.rig, name, body.angle))
    m = live.state().master(name)
    return {"name": name, "jaw_command": m.jaw_command, "jaw": m.jaw}


@router.put("/sessions/{id}/operator", summary="The operator is present, or away (operator)",
            description="present: false and no master drives its robot (each is disabled, its robot holds under its "
            "constraints); true and each follows again from where it is (absolute alignment: once aligned). "
            "A scene with require_operator = true starts without an operator.")
def put_operator(live: Operator, body: OperatorPresence) -> dict:
    live.loop.apply(commands.operator_present(body.present))
    snap = live.state()
    return {"present": snap.operator_present, "masters": {m.name: m.state for m in snap.masters}}


@router.put("/sessions/{id}/masters/{name}/lock", summary="Lock or unlock a master's translation and rotation "
            "(operator)", description="A locked part of the desired pose holds its value at the moment of locking; "
            "unlocking follows again from there (an unlocked rotation in absolute alignment realigns first).")
def put_lock(live: Operator, name: str, body: Locks) -> dict:
    _known_master(live, name)
    live.loop.apply(commands.locks(live.scene, name, body.translation, body.rotation))
    m = live.state().master(name)
    return {"name": name, "translation": m.translation_locked, "rotation": m.rotation_locked, "state": m.state}


@router.put("/sessions/{id}/masters/{name}/alignment", summary="A master's orientation alignment (operator)",
            description="mode offset: the orientation offset of engaging is kept; absolute: after engaging (operator "
            "present, clutch released) the master must come within tolerance (rad) of its tool's orientation "
            "setpoint in its registration frame before it drives the tool (state aligning until then).")
def put_alignment(live: Operator, name: str, body: Alignment) -> dict:
    _known_master(live, name)
    live.loop.apply(commands.alignment(live.scene, name, body.mode, body.tolerance))
    m = live.state().master(name)
    return {"name": name, "mode": m.alignment, "tolerance": m.alignment_tolerance, "state": m.state,
            "error": m.alignment_error, "aligned_wxyz": list(m.align_wxyz)}


@router.put("/sessions/{id}/masters/{name}/registration", summary="The frame a master moves in (operator)",
            description="world, or camera: master motion in the scene camera's frame (+x right, +y down in the "
            "image, +z the view direction). Changing it does not move the tool.")
def put_registration(live: Operator, name: str, body: Registration) -> dict:
    _known_master(live, name)
    live.loop.apply(commands.registration(live.scene, name, body.frame))
    m = live.state().master(name)
    return {"name": name, "frame": m.registration, "wxyz": list(m.registration_wxyz)}


@router.patch("/sessions/{id}/params", summary="Change parameters, any subset, all or nothing (operator)")
def patch_params(live: Operator, body: Params) -> dict:
    given = body.given()
    if not given:
        raise ApiError(422, "params: give at least one parameter", "params", list(Params.model_fields))
    live.loop.set_params(**given)
    return _params_of(live.state())


@router.patch("/sessions/{id}/constraints/{cid}", summary="Enable, disable or move a constraint (operator)",
              description="enabled, d_safe, a plane's point and normal, a sphere's center and radius, a cuboid's "
              "center, half_extents and wxyz (SI units). Everything is checked first, as the scene file is: a bad "
              "value gets 422 and nothing changes. Returns the constraint's state after the change.")
def patch_constraint(live: Operator, cid: str, body: ConstraintEdit) -> dict:
    _known_constraint(live, cid)
    geometry = body.geometry()
    if body.enabled is None and not geometry:
        raise ApiError(422, "enabled: give enabled or a value to change (what the constraint's kind allows)", "enabled",
                       list(ConstraintEdit.model_fields))
    todo = ([commands.constraint_enabled(live.scene, cid, body.enabled)] if body.enabled is not None else []) + \
        ([commands.constraint_geometry(live.scene, cid, geometry)] if geometry else [])
    for c in todo:  # all built (checked) before any is applied
        live.loop.apply(c)
    state = live.state().constraint(cid)
    return {"id": cid, "enabled": state.enabled, "geometry": dict(state.geometry)}


@router.post("/sessions/{id}/step", summary="Advance a non-realtime session n control periods (operator)")
def step(live: Operator, body: Step) -> dict:
    if live.is_realtime:
        raise ApiError(409, f"session {live.id!r} runs in real time; only a session created with "
                       "realtime: false can be stepped", "realtime", [False])
    live.loop.step(body.steps)
    return state_json(live)


@router.post("/sessions/{id}/reset", summary="Back to the session's configured start (operator)")
def reset(live: Operator, request: Request) -> dict:
    registry_of(request).reset(live)
    return state_json(live)


@router.post("/sessions/{id}/pause", summary="Pause a realtime session's control loop (operator)")
def pause(live: Operator) -> dict:
    _realtime(live)
    live.loop.pause()
    return live.loop.stats().to_json()


@router.post("/sessions/{id}/resume", summary="Resume a realtime session's control loop (operator)")
def resume(live: Operator) -> dict:
    _realtime(live)
    live.loop.resume()
    return live.loop.stats().to_json()


@router.post("/sessions/{id}/share", summary="A share link for the session's current configuration")
def share(live: Live, request: Request) -> dict:
    config = live.configuration()
    links = session_links(request, live)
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
                snap = await run_in_threadpool(state_json, live)
                yield f"event: state\nid: {n}\ndata: {json.dumps(finite(snap), allow_nan=False)}\n\n"
                n += 1
                next_t += 1.0 / rate
                await asyncio.sleep(max(0.0, next_t - loop.time()))
        finally:
            reg.streams -= 1

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
