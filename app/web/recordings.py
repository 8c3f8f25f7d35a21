"""The recordings routes: start, stop, list, download, delete a session's MCAP recordings.

Starting, stopping and deleting need the operator token; listing and downloading need none
(as reading a session's state). Files live in the server's recordings folder
(``service.recordings``): a client names a recording by its id, never by a path. A
recording being made downloads as it was at its last flush (a complete MCAP file).
"""

from __future__ import annotations

from collections.abc import Iterator

from fastapi import APIRouter, Body, Request
from fastapi.responses import FileResponse, StreamingResponse
from pydantic import Field

from ..service.recordings import RecordingProblem
from .deps import Live, Operator, base_url, registry_of
from .errors import ApiError
from .models import FiniteFloat, Strict

router = APIRouter(prefix="/api")
MEDIA_TYPE = "application/octet-stream"


class StartRecording(Strict):
    rate_hz: FiniteFloat | None = Field(
        None, description="rows per second of simulated time; null: every control period")
    images: bool | None = Field(
        None, description="the scene camera's images too (JPEG and CameraInfo at 30 Hz, /endoscope/left/...); "
        "null: the server's default (off)")


def _store(request: Request):
    return registry_of(request).recordings


def _described(request: Request, sid: str, info: dict) -> dict:
    return {**info, "url": f"{base_url(request)}/api/sessions/{sid}/recordings/{info['id']}"}


def _problem(exc: RecordingProblem) -> ApiError:
    return ApiError(exc.status, str(exc), exc.field, exc.allowed)


@router.post("/sessions/{id}/recordings", status_code=201, summary="Start recording the session as MCAP (operator)",
             description="Every control period (rate_hz null, the default) or rate_hz rows per second of simulated "
             "time, on CRTK-named ROS 2 channels (/{robot}/measured_js, measured_cp, setpoint_cp, "
             "/{master}/measured_cp, servo_cf, state, /constraints, /controller), with the scene, overrides and "
             "versions as metadata and the input log attached for bit-for-bit replay. 409 while one is recording; "
             "507 when the recordings folder is at its cap or the disk is nearly full.")
def start_recording(live: Operator, request: Request, body: StartRecording | None = Body(None)) -> dict:
    try:
        body = body or StartRecording()
        info = _store(request).start(live, body.rate_hz, body.images)
    except RecordingProblem as exc:
        raise _problem(exc) from None
    return _described(request, live.id, info)


@router.post("/sessions/{id}/recordings/{rid}/stop", summary="Stop a recording (operator)")
def stop_recording(live: Operator, rid: str, request: Request) -> dict:
    try:
        return _described(request, live.id, _store(request).stop(live.id, rid))
    except RecordingProblem as exc:
        raise _problem(exc) from None


@router.get("/sessions/{id}/recordings", summary="The session's recordings: id, start, duration, size, state")
def list_recordings(live: Live, request: Request) -> list[dict]:
    return [_described(request, live.id, r) for r in _store(request).list(live.id)]


@router.get("/sessions/{id}/recordings/{rid}", summary="Download a recording (.mcap)", response_class=FileResponse)
def download_recording(live: Live, rid: str, request: Request):
    try:
        path, recording = _store(request).path(live.id, rid)
    except RecordingProblem as exc:
        raise _problem(exc) from None
    name = f"{live.scene_id}-{rid}.mcap"
    if recording is None:
        return FileResponse(path, media_type=MEDIA_TYPE, filename=name)
    length, end = recording.sealed()
    return StreamingResponse(_sealed(path, length, end), media_type=MEDIA_TYPE,
                             headers={"Content-Disposition": f'attachment; filename="{name}"',
                                      "Content-Length": str(length + len(end))})


def _sealed(path, length: int, end: bytes, block: int = 1 << 20) -> Iterator[bytes]:
    """The first ``length`` bytes of a file being recorded (they do not change), then ``end``."""
    with open(path, "rb") as f:
        left = length
        while left > 0:
            data = f.read(min(block, left))
            if not data:
                break
            left -= len(data)
            yield data
    yield end


@router.delete("/sessions/{id}/recordings/{rid}", summary="Delete a recording (operator)")
def delete_recording(live: Operator, rid: str, request: Request) -> dict:
    try:
        _store(request).delete(live.id, rid)
    except RecordingProblem as exc:
        raise _problem(exc) from None
    return {"deleted": rid}
