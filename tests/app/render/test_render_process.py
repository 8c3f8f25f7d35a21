"""The render process: a served session's image periods drawn off its control loop, recorded with the
session's recording and re-rendered by ``replay --check``; without GL, the session runs on without
images and says why (a subprocess whose EGL library is missing, for real)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import pytest

from app.recording.channels import keep_step
from app.recording.check import check_recording
from app.recording.images import image_topic
from app.recording.reader import RecordingFile
from app.service.recordings import RecordingStore
from app.service.registry import Registry

pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")

from app.render.process import RenderProcess, decode_jpeg  # noqa: E402

SCENE = "dvrk_peg_transfer"


@pytest.fixture
def registry(tmp_path):
    reg = Registry(console_factory=None, control_process=False, recordings=RecordingStore(tmp_path))
    yield reg
    reg.close()


def _wait(condition, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def test_the_render_process_draws_the_image_periods_of_the_ring(registry):
    live = registry.create(SCENE)
    proc = RenderProcess(live.loop).start()
    try:
        heard = []
        proc.subscribe(heard.append)
        assert proc.wait_ready(), proc.reason
        _wait(lambda: sum(bool(im.jpegs) for im in heard) >= 3)
        proc.unsubscribe(heard.append)
        lost, got = proc.lost, list(heard)
        dt = live.scene.controller.dt
        for im in got:  # every picked period, drawn or not, in order
            assert keep_step(im.step, dt, proc.rate_hz)  # the first period of its 1/30 s
            assert math.isclose(im.time, im.step * dt, rel_tol=0, abs_tol=1e-9)  # the control clock
        assert [im.step for im in got] == sorted({im.step for im in got})
        drawn = [im for im in got if im.jpegs]
        assert all(decode_jpeg(im.jpegs[0]).shape == (480, 640, 3) for im in drawn)
        assert len(got) - len(drawn) <= lost
        assert proc.latest is not None and proc.rendered >= 3
        assert [i.width for i in proc.infos] == [640]
    finally:
        proc.stop()
    assert proc.state == "stopped"


def test_a_served_recording_holds_the_render_process_images_and_checks(registry):
    live = registry.create(SCENE)
    info = registry.recordings.start(live, images=True)
    assert info["images_unavailable"] is None
    _wait(lambda: registry.recordings.info(live.id, info["id"])["images"] >= 3, timeout=300.0)
    assert registry.recordings.renders.latest_image(live)[:2] == b"\xff\xd8"  # a JPEG, for the API
    done = registry.recordings.stop(live.id, info["id"])
    assert done["state"] == "stopped" and done["images"] >= 3
    path = registry.recordings.root / live.id / f"{info['id']}.mcap"
    rf = RecordingFile(path)
    dt = live.scene.controller.dt
    steps = [m.sequence for ch, m in rf.messages() if ch.topic == image_topic(0)]
    assert steps and int(rf.end["images"]) == len(steps) and int(rf.end["images_lost"]) >= 0
    assert all(keep_step(k, dt, 30.0) for k in steps) and steps == sorted(steps)
    times = [m.log_time for _, m in rf.messages()]
    assert times == sorted(times)  # each image right after its period's row: the file in step order
    result = check_recording(path)
    assert result.ok, result.difference
    assert result.images == len(steps)


NO_GL = """
import json, time
from app.service.recordings import RecordingStore
from app.service.registry import Registry
reg = Registry(console_factory=None, control_process=False, recordings=RecordingStore({root!r}))
live = reg.create("dvrk_peg_transfer")
renders = reg.recordings.renders
first = renders.latest_image(live)
proc = renders.wait_ready(live)
why = renders.why_no_image(live)
info = reg.recordings.start(live, images=True)
p0 = live.loop.stats().periods
time.sleep(0.5)
done = reg.recordings.stop(live.id, info["id"])
out = dict(first=first is None, proc=proc is None, why=why, unavailable=info["images_unavailable"],
           periods=live.loop.stats().periods - p0, state=done["state"], images=done["images"])
reg.close()
print(json.dumps(out))
"""


def test_without_gl_the_session_runs_on_without_images_and_says_why(tmp_path):
    env = dict(os.environ, GLCONTEXT_LINUX_LIBEGL="/nonexistent/libEGL.so.1")
    run = subprocess.run([sys.executable, "-c", NO_GL.format(root=str(tmp_path))], env=env, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["first"] and out["proc"]
    assert "cannot start an OpenGL 3.3 context on EGL" in out["why"] and "apt-get install libegl1" in out["why"]
    assert "\n" not in out["why"]
    assert out["unavailable"] == out["why"]  # the recording's info says why it has no images
    assert out["periods"] > 0 and out["state"] == "stopped" and out["images"] is None
