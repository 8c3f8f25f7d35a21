"""A session's remote arms and masters over HTTP: their status, and the operator's Enable and Home.

    GET  /api/sessions/{id}                       ... "remote": [LinkStatus.to_json(), ...] or null
    POST /api/sessions/{id}/remote/{name}/state   {"command": "enable" | "home"}   (operator token)

The state command goes to the arm only when the operator asks (here, or the console's buttons):
vfi-teleop never sends one by itself. A session without remote robots is 409, an unknown arm 404
naming the session's remote arms, a command not allowed 422 naming the allowed ones; a link that
fails to send is 502 with its reason. Nothing here raises past the error handlers.
"""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from ..bridge.remote.status import OPERATOR_REQUESTS, LinkStatus
from ..service.registry import LiveSession
from .deps import Operator, link_statuses
from .errors import ApiError

router = APIRouter(prefix="/api/sessions/{id}/remote")


class StateRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    command: str = Field(description=f"one of {', '.join(OPERATOR_REQUESTS)}: the CRTK state_command sent to the arm")


def _arm(live: LiveSession, name: str) -> LinkStatus:
    statuses = link_statuses(live)
    if statuses is None:
        raise ApiError(409, f"session {live.id!r} has no remote robots (its scene's robots are simulated)", "remote")
    arms = [s for s in statuses if s.kind == "arm"]
    hit = next((s for s in arms if s.name == name), None)
    if hit is None:
        what = "a master takes no state command" if any(s.name == name for s in statuses) else "unknown"
        raise ApiError(404, f"no remote arm {name!r} in session {live.id!r} ({what})", "name", [s.name for s in arms])
    return hit


@router.post("/{name}/state", summary="Send enable or home to a remote arm (operator)",
             description="The CRTK state_command the operator asks for: enable, or home (the arm must be enabled "
             "first). vfi-teleop sends none by itself. Returns the arm's status after the request was sent; its "
             "operating_state changes when the arm answers. 409: the session has no remote robots; 404: no such "
             "remote arm (allowed: the session's remote arms); 422: a command not allowed; 502: the link did not "
             "send it.")
async def request_state(live: Operator, name: str, body: StateRequest) -> dict:
    _arm(live, name)
    if body.command not in OPERATOR_REQUESTS:
        raise ApiError(422, f"command: {body.command!r} is not an operator's request", "command",
                       list(OPERATOR_REQUESTS))
    try:
        await run_in_threadpool(live.remote.request_state, name, body.command)
    except ValueError as exc:
        raise ApiError(422, f"{name}: {exc}", "command", list(OPERATOR_REQUESTS)) from exc
    except Exception as exc:  # noqa: BLE001 - the link failed to send: say so, never a 500
        raise ApiError(502, f"{name}: {body.command} not sent ({type(exc).__name__}: {exc})", "name") from exc
    return {"name": name, "command": body.command, "status": _arm(live, name).to_json()}
