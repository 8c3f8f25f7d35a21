"""Error bodies and JSON output of the HTTP API.

Every error is a 4xx (or, for a bug, a traceback-free 500) with the body
``{"error": message, "field": name or null, "allowed": what is allowed or null}``; a control
loop that is down, or no room for another realtime session (``capacity``: how many run and
fit), is a 503 with the same body.
Responses are strict JSON: NaN and infinity become null.
"""

from __future__ import annotations

import json
import logging
import math
import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..runtime import LoopUnavailable
from ..service.admission import CapacityError
from ..service.config import param_allowed
from ..service.registry import SessionLimitError, UnknownSession
from ..sim.commands import MAX_STEPS_PER_CALL
from ..sim.errors import InputError, SceneError
from ..sim.kinds import LIVE_ALLOWED
from ..sim.scene import scene_ids

log = logging.getLogger("vfi_teleop.api")


def finite(x: Any) -> Any:
    """``x`` with every non-finite float replaced by None (recursively)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    if hasattr(x, "tolist"):  # numpy scalars and arrays
        return finite(x.tolist())
    return x


class FiniteJSONResponse(JSONResponse):
    """JSON with NaN / infinity mapped to null, so every response parses as strict JSON."""

    def render(self, content: Any) -> bytes:
        return json.dumps(finite(content), allow_nan=False, separators=(",", ":")).encode()


class ApiError(Exception):
    def __init__(self, status: int, error: str, field: str | None = None, allowed: Any = None,
                 headers: dict[str, str] | None = None):
        super().__init__(error)
        self.status, self.error, self.field, self.allowed = status, error, field, allowed
        self.headers = headers


def error_body(error: str, field: str | None = None, allowed: Any = None, **extra) -> dict:
    return {"error": error, "field": field, "allowed": allowed, **extra}


ALLOWED = {
    "position": "3 finite numbers [x, y, z] (m)",
    "wxyz": "4 finite numbers [w, x, y, z], not all zero (normalised if not unit)",
    "engaged": "true or false",
    "enabled": "true or false",
    "steps": f"a whole number in [1, {MAX_STEPS_PER_CALL}]",
    "realtime": "true or false",
    "scene": "a scene id (GET /api/scenes)",
    "rate": "a number of events per second in (0, 60]",
    "count": "a whole number >= 1",
    "body": "a JSON object",
    "angle": "a finite number within the jaw joint's limits (rad; m for a prismatic gripper)",
    "present": "true or false",
    "translation": "true or false",
    "rotation": "true or false",
    "mode": "offset or absolute",
    "tolerance": "a number in (0, pi] rad",
    "frame": "world, or camera when the scene declares a camera",
    **{k: v for k, v in LIVE_ALLOWED.items() if k != "wxyz"},  # constraint geometry (PATCH .../constraints/{cid})
}

TYPE_ALLOWED = {
    "bool_type": "true or false", "bool_parsing": "true or false",
    "float_type": "a finite number", "float_parsing": "a finite number", "finite_number": "a finite number",
    "int_type": "a whole number", "int_parsing": "a whole number", "int_from_float": "a whole number",
    "string_type": "a string", "dict_type": "a JSON object", "model_type": "a JSON object",
    "list_type": "a list",
}


def _fields_at(request: Request, path: list[str]) -> list[str] | None:
    """The field names of the request body's model at ``path`` (for an unknown-field error)."""
    import typing

    from pydantic import BaseModel

    route = request.scope.get("route")
    field = getattr(route, "body_field", None)
    model = getattr(getattr(field, "field_info", None), "annotation", None)
    key_next = False
    for part in path:
        if key_next:  # a key of a dict[str, Model]
            key_next = False
            continue
        if not (isinstance(model, type) and issubclass(model, BaseModel)) or part not in model.model_fields:
            return None
        model = model.model_fields[part].annotation
        key_next = typing.get_origin(model) is dict
        args = [a for a in typing.get_args(model) if a is not type(None)]
        if args and not (isinstance(model, type) and issubclass(model, BaseModel)):
            model = args[-1]
    if isinstance(model, type) and issubclass(model, BaseModel):
        return list(model.model_fields)
    return None


_FIELD = re.compile(r"^([A-Za-z_][\w.\[\]]*): (.*)$", re.S)


def field_and_allowed(msg: str) -> tuple[str | None, Any]:
    """(field, allowed) from a message of the form 'field: ...; allowed: ...' or '...must be X...'."""
    m = _FIELD.match(msg)
    field = m.group(1) if m else None
    allowed = None
    if "allowed: " in msg:
        allowed = msg.split("allowed: ", 1)[1]
    elif m and "must be " in m.group(2):
        allowed = m.group(2).split("must be ", 1)[1].split(", got")[0]
    elif m and "expected " in m.group(2):
        allowed = m.group(2).split("expected ", 1)[1].split(", got")[0]
    if allowed is None and field is not None:
        allowed = ALLOWED.get(field.split(".")[-1]) or param_allowed(field.split(".")[-1]) or None
    return field, allowed


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        errors = []
        for err in exc.errors():
            loc = [str(p) for p in err.get("loc", ()) if p not in ("body", "query", "path")]
            field = ".".join(loc) or "body"
            name = next((p for p in reversed(loc) if not p.isdigit()), field)
            msg = err.get("msg", "invalid")
            if err.get("type") == "json_invalid":
                field, name, msg = "body", "body", "the body is not valid JSON"
            elif err.get("type") == "extra_forbidden":
                msg = "unknown field"
            got = err.get("input")
            text = f"{field}: {msg}" + (f" (got {got!r})" if err.get("type") not in ("missing", "json_invalid")
                                        and not isinstance(got, dict) else "")
            allowed = ALLOWED.get(name) or param_allowed(name) or None
            if err.get("type") == "extra_forbidden":
                allowed = _fields_at(request, loc[:-1]) or allowed
            allowed = allowed or TYPE_ALLOWED.get(err.get("type", ""))
            errors.append(error_body(text, field, allowed))
        first = errors[0] if errors else error_body("invalid request")
        return FiniteJSONResponse(finite({**first, "errors": errors}), status_code=422)

    @app.exception_handler(ApiError)
    async def _api(request: Request, exc: ApiError):
        return FiniteJSONResponse(error_body(exc.error, exc.field, exc.allowed), status_code=exc.status,
                                  headers=exc.headers)

    @app.exception_handler(LoopUnavailable)
    async def _loop_down(request: Request, exc: LoopUnavailable):
        sid = request.path_params.get("id", "{id}")
        allowed = (f"retry after {exc.retry_after:g} s" if exc.retry_after is not None
                   else f"POST /api/sessions/{sid}/reset starts the control loop again")
        headers = {"Retry-After": str(max(1, round(exc.retry_after)))} if exc.retry_after is not None else None
        return FiniteJSONResponse(error_body(str(exc), "control", allowed, control=exc.status.to_json()),
                                  status_code=503, headers=headers)

    @app.exception_handler(InputError)
    async def _input(request: Request, exc: InputError):
        field, allowed = field_and_allowed(str(exc))
        return FiniteJSONResponse(error_body(str(exc), field, allowed), status_code=422)

    @app.exception_handler(SceneError)
    async def _scene(request: Request, exc: SceneError):
        return FiniteJSONResponse(error_body(str(exc), "scene", scene_ids()), status_code=422)

    @app.exception_handler(UnknownSession)
    async def _unknown(request: Request, exc: UnknownSession):
        allowed = exc.known or "the id of a live session (GET /api/sessions); none is live"
        return FiniteJSONResponse(error_body(str(exc), "id", allowed), status_code=404)

    @app.exception_handler(SessionLimitError)
    async def _limit(request: Request, exc: SessionLimitError):
        return FiniteJSONResponse(error_body(str(exc), "sessions", None), status_code=429,
                                  headers={"Retry-After": "60"})

    @app.exception_handler(CapacityError)
    async def _capacity(request: Request, exc: CapacityError):
        cap = exc.capacity
        allowed = [False] if cap.admits_stepped else None
        return FiniteJSONResponse(error_body(str(exc), "realtime", allowed, capacity=cap.to_json()), status_code=503)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        detail = exc.detail if isinstance(exc.detail, str) else json.dumps(exc.detail)
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"no such page: {request.url.path}; the API is under /api (see /docs)"
        return FiniteJSONResponse(error_body(detail), status_code=exc.status_code, headers=exc.headers)

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception):
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        return FiniteJSONResponse(error_body(f"internal error ({type(exc).__name__}); this is a bug, "
                                             "please report it with the request that caused it"), status_code=500)
