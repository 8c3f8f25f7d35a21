"""GET /api/sessions/{id}/camera.mjpeg: a multipart/x-mixed-replace stream of the session's images, at
a bounded rate, readable as camera.jpg is; clear JSON errors before the first frame."""

from __future__ import annotations

import io
import math
import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from tests.app.web.conftest import SCENE

pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")

from PIL import Image  # noqa: E402

from app.render.gl import RendererUnavailable  # noqa: E402
from app.render.renderer import Renderer  # noqa: E402
from app.web import camera  # noqa: E402
from app.web.app import create_app  # noqa: E402


def _jpegs(body: bytes, boundary: str = "frame") -> list[np.ndarray]:
    """The images of a multipart body, each part's length taken from its Content-Length."""
    out, at = [], 0
    sep = f"--{boundary}\r\n".encode()
    while at < len(body):
        assert body.startswith(sep, at), body[at:at + 80]
        head_end = body.index(b"\r\n\r\n", at)
        head = dict(line.split(": ", 1) for line in body[at + len(sep):head_end].decode().split("\r\n"))
        assert head["Content-Type"] == "image/jpeg"
        n = int(head["Content-Length"])
        out.append(np.asarray(Image.open(io.BytesIO(body[head_end + 4:head_end + 4 + n])).convert("RGB"), float))
        at = head_end + 4 + n + 2
    return out


def test_the_stream_gives_the_sessions_images(client, registry, session):
    sid, op = session
    assert client.post(f"/api/sessions/{sid}/step", json={"steps": 100}, headers=op).status_code == 200
    r = client.get(f"/api/sessions/{sid}/camera.mjpeg", params={"count": 3})  # no token, as camera.jpg
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "multipart/x-mixed-replace; boundary=frame"
    frames = _jpegs(r.content)
    assert len(frames) == 3 and all(f.shape == (480, 640, 3) for f in frames)
    live = registry.get(sid)
    (want,) = Renderer(live.loop.rig).render(live.state())
    for got in frames:  # the session stands still: every frame is its image
        assert 10 * math.log10(255.0 ** 2 / np.mean((got - want) ** 2)) >= 30.0
    assert client.app.state.cameras._streams == 0  # the slot is given back


def test_the_rate_is_bounded_by_fps(client, session):
    sid, _ = session
    t0 = time.monotonic()
    r = client.get(f"/api/sessions/{sid}/camera.mjpeg", params={"count": 4, "fps": 5})
    assert r.status_code == 200 and len(_jpegs(r.content)) == 4
    assert time.monotonic() - t0 >= 3 / 5  # 4 frames at 5 a second span at least 0.6 s


@pytest.mark.parametrize("fps", ["0", "-1", "30.5", "1000", "nan", "inf", "fast"])
def test_fps_out_of_its_bound_gets_422_naming_it(client, session, fps):
    sid, _ = session
    r = client.get(f"/api/sessions/{sid}/camera.mjpeg", params={"fps": fps})
    assert r.status_code == 422, r.text
    assert r.json()["field"].endswith("fps") and "fps" in r.json()["error"], r.json()


def test_other_errors_are_json_before_the_stream(client, registry, session, monkeypatch):
    sid, _ = session
    r = client.get(f"/api/sessions/{sid}/camera.mjpeg", params={"eye": "middle"})
    assert r.status_code == 422 and r.json()["field"] == "eye"
    assert client.get("/api/sessions/nope/camera.mjpeg").status_code == 404
    r = client.post("/api/sessions", json={"scene": "infant_peg_transfer", "realtime": False})
    other = r.json()["id"]
    r = client.get(f"/api/sessions/{other}/camera.mjpeg")
    registry.delete(other)
    assert r.status_code == 404 and "declares no [camera]" in r.json()["error"]
    monkeypatch.setattr(camera, "MAX_STREAMS", 0)
    r = client.get(f"/api/sessions/{sid}/camera.mjpeg")
    assert r.status_code == 503 and "at most 0" in r.json()["error"]
    assert client.app.state.cameras._streams == 0


def test_a_machine_that_cannot_render_gets_503_json(registry, monkeypatch):
    def unavailable(rig):
        raise RendererUnavailable("rendering needs EGL and OpenGL (no libEGL found): apt-get install libegl1")

    monkeypatch.setattr(camera, "Renderer", unavailable)
    with TestClient(create_app(registry, sessions_per_minute=10_000), raise_server_exceptions=False) as c:
        sid = c.post("/api/sessions", json={"scene": SCENE, "realtime": False}).json()["id"]
        r = c.get(f"/api/sessions/{sid}/camera.mjpeg")
        registry.delete(sid)
        assert r.status_code == 503 and r.json()["error"].endswith("apt-get install libegl1"), r.text
        assert c.app.state.cameras._streams == 0


def test_the_stream_ends_when_the_session_closes(client, registry):
    sid = client.post("/api/sessions", json={"scene": SCENE, "realtime": False}).json()["id"]
    closer = threading.Timer(2.0, registry.delete, (sid,))
    closer.start()
    r = client.get(f"/api/sessions/{sid}/camera.mjpeg", params={"fps": 2})  # no count: ends with the session
    closer.join()
    assert r.status_code == 200 and len(_jpegs(r.content)) >= 1
    assert client.app.state.cameras._streams == 0


def test_a_served_stream_arrives_frame_by_frame_and_a_client_leaving_frees_its_slot():
    import httpx

    from app.service.registry import Registry
    from app.web.app import running
    from tests.polling import wait_for

    reg = Registry(console_factory=None, max_sessions=2)
    try:
        with running(reg, "127.0.0.1", 0) as srv:
            base = f"http://127.0.0.1:{srv.port}/api/sessions"
            sid = httpx.post(base, json={"scene": SCENE, "realtime": True}, timeout=120).json()["id"]
            with httpx.stream("GET", f"{base}/{sid}/camera.mjpeg", timeout=120) as r:  # no count: no end
                assert r.status_code == 200
                body = b""
                for chunk in r.iter_bytes():
                    body += chunk
                    if body.count(b"--frame\r\n") >= 3:
                        break
            assert len(_jpegs(body[:body.rindex(b"--frame\r\n")])) == 2
            cams = srv.server.config.app.state.cameras
            assert wait_for(lambda: cams._streams == 0, timeout=30.0)
    finally:
        reg.close()


def test_a_stream_never_started_holds_no_slot_and_one_over_the_bound_ends_at_once(client, registry, session):
    import asyncio

    sid, _ = session
    cams, live = client.app.state.cameras, registry.get(sid)
    parts = cams.stream(live, "left", 30.0, lambda: True, count=2)
    del parts  # a response that never started (the client left before it)
    assert cams._streams == 0

    async def take(parts):
        return [p async for p in parts]
    assert len(asyncio.run(take(cams.stream(live, "left", 30.0, lambda: True, count=2)))) == 2
    parts = cams.stream(live, "left", 30.0, lambda: True, count=2)
    cams._streams = camera.MAX_STREAMS  # the others started between the check and this one's first part
    try:
        assert asyncio.run(take(parts)) == []
    finally:
        cams._streams = 0
