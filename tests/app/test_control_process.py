"""A session's control loop in a process of its own (app.control_process)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from app.control_process import ControlProcess, wait_until_running
from app.registry import Registry
from app.session import InputError, Session

from ..polling import wait_for


@pytest.fixture(scope="module")
def cp():
    rt = ControlProcess(Session.from_id("dvrk_peg_transfer")).start()
    wait_until_running(rt)
    yield rt
    rt.stop()


def master(rt):
    m = rt.snapshot()["masters"][0]
    return m["name"], np.array(m["position"]), m["wxyz"]


def test_the_child_steps_at_the_control_rate_and_the_tool_follows_the_master(cp):
    s0 = cp.snapshot()["steps"]
    name, p0, wxyz = master(cp)
    t0 = time.monotonic()
    cp.session.set_master_pose(name, p0 + [0.02, 0.0, 0.0], wxyz)  # 10 mm at the slave (scale 0.5)
    assert wait_for(lambda: cp.snapshot()["steps"] >= s0 + 1000, timeout=10.0)
    elapsed = time.monotonic() - t0
    snap = cp.snapshot()
    assert (snap["steps"] - s0) / elapsed > 500  # periods of 1 ms (loosely: the machine is shared)
    robot = next(r for r in snap["robots"] if r["name"] == snap["masters"][0]["robot"])
    assert np.allclose(robot["desired"]["position"], np.array(robot["tip"]["position"]), atol=5e-4)
    # the mirror follows the child's state (checkpoints at 10 Hz and with every answer)
    assert wait_for(lambda: cp.session.steps >= snap["steps"], timeout=5.0)
    assert np.allclose(cp.session.masters[name].position, p0 + [0.02, 0.0, 0.0])
    stats = cp.stats()
    assert stats["periods"] > 0 and stats["failed_solves"] == 0


def test_bad_input_is_the_sessions_input_error_and_changes_nothing(cp):
    before = cp.snapshot()["params"]["beta"]
    plain = Session.from_id("dvrk_peg_transfer")
    with pytest.raises(InputError) as want:
        plain.set_params(beta=2.0)
    with pytest.raises(InputError) as got:
        cp.session.set_params(beta=2.0)
    assert str(got.value) == str(want.value)
    assert cp.snapshot()["params"]["beta"] == before
    with pytest.raises(InputError, match="unknown master"):
        cp.session.set_master_pose("nobody", [0, 0, 0], [1, 0, 0, 0])


def test_an_answer_carries_the_state_after_the_command(cp):
    cp.session.set_params(beta=0.25)
    assert cp.snapshot()["params"]["beta"] == 0.25  # no waiting for the next publish
    assert cp.session.params.beta == 0.25  # the mirror too
    cp.session.set_constraint_enabled("shaft_shaft", False)
    c = next(c for c in cp.snapshot()["constraints"] if c["id"] == "shaft_shaft")
    assert c["enabled"] is False
    cp.session.set_constraint_enabled("shaft_shaft", True)
    cp.session.set_params(beta=0.5)


def test_pause_step_and_resume(cp):
    cp.pause()
    s0 = cp.snapshot()["steps"]
    time.sleep(0.2)
    assert cp.snapshot()["steps"] == s0 and cp.stats()["paused"]
    cp.session.step(5)
    assert cp.snapshot()["steps"] == s0 + 5
    with pytest.raises(InputError, match="steps"):
        cp.session.step(0)
    cp.resume()
    assert wait_for(lambda: cp.snapshot()["steps"] > s0 + 50, timeout=5.0)


def test_recording_is_written_by_the_child(cp, tmp_path):
    name, p0, wxyz = master(cp)
    cp.session.start_recording()
    cp.session.set_master_pose(name, p0 + [0.0, 0.01, 0.0], wxyz)
    time.sleep(0.1)
    path = tmp_path / "rec.json"
    cp.session.save_recording(path)
    data = json.loads(path.read_text())
    ops = [e["op"] for e in data["events"]]
    assert "pose" in ops and "step" in ops
    s0 = cp.snapshot()["steps"]
    with pytest.raises(InputError, match="save_recording failed: FileNotFoundError"):
        cp.session.save_recording(tmp_path / "no" / "such" / "dir" / "rec.json")
    assert wait_for(lambda: cp.snapshot()["steps"] > s0 + 50, timeout=5.0)  # and the loop goes on


def test_stop_ends_the_process_and_inputs_then_run_here():
    rt = ControlProcess(Session.from_id("dvrk_peg_transfer")).start()
    wait_until_running(rt)
    proc = rt._proc
    rt.stop()
    assert not proc.is_alive()
    rt.session.step(3)  # no process any more: the mirror itself steps
    assert rt.session.snapshot()["steps"] == rt.session.steps


def test_a_dead_control_process_is_an_input_error_not_a_hang():
    rt = ControlProcess(Session.from_id("dvrk_peg_transfer")).start()
    wait_until_running(rt)
    rt._proc.kill()
    rt._proc.join(5)
    assert wait_for(lambda: rt._dead is not None, timeout=5.0)
    name, p0, wxyz = master(rt)
    with pytest.raises(InputError, match="stopped"):
        rt.session.set_master_pose(name, p0, wxyz)
    rt.stop()


def test_registry_runs_realtime_sessions_in_processes_when_asked():
    reg = Registry(control_process=True)
    try:
        live = reg.create("dvrk_peg_transfer", realtime=True)
        assert isinstance(live.realtime, ControlProcess)
        wait_until_running(live.realtime)
        assert wait_for(lambda: live.state()["steps"] > 100, timeout=10.0)
    finally:
        reg.close()
