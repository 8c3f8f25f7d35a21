"""The supervised control process (app.runtime.process): killed for real (SIGKILL, SIGSTOP),
it is restarted from the last checkpoint; the robots continue from the state last seen;
commands meanwhile are refused with LoopUnavailable; three deaths within a minute mark it
failed until a reset; one session's crash leaves the others alone."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from app.runtime import LoopUnavailable, ProcessLoop
from app.runtime.process import HANG_AFTER
from app.sim.scene import load_scene

from ...polling import wait_for

SCENE = "dvrk_peg_transfer"


@pytest.fixture
def loop():
    lp = ProcessLoop(load_scene(SCENE)).start()
    yield lp
    lp.stop()


def kill(lp: ProcessLoop, sig=signal.SIGKILL) -> int:
    pid = lp.control().pid
    os.kill(pid, sig)
    return pid


def running_again(lp: ProcessLoop, restarts: int, timeout: float = 10.0) -> bool:
    return wait_for(lambda: lp.control().state == "running" and lp.control().restarts >= restarts, timeout)


def test_a_killed_process_is_restarted_and_time_advances_again(loop):
    assert wait_for(lambda: loop.snapshot().steps > 200, timeout=10.0)
    pid = kill(loop)
    assert running_again(loop, 1)
    st = loop.control()
    assert st.restarts == 1 and st.pid not in (None, pid) and "SIGKILL" in st.last_error
    t = loop.snapshot().time
    assert wait_for(lambda: loop.snapshot().time > t + 0.1, timeout=5.0)
    assert wait_for(lambda: loop.stats().rate_hz > 100.0, timeout=5.0)
    loop.set_params(beta=0.8)  # commands work again
    assert loop.snapshot().params.beta == 0.8


def test_paused_restart_keeps_the_state_bit_for_bit_and_stepping_continues_from_it(loop):
    name = loop.snapshot().masters[0].name
    p0 = np.array(loop.snapshot().master(name).position)
    loop.set_master_pose(name, p0 + [0.02, 0.0, 0.01], [1.0, 0.0, 0.0, 0.0])
    assert wait_for(lambda: loop.snapshot().steps > 300, timeout=10.0)
    loop.pause()
    before = loop.snapshot()
    kill(loop)
    assert running_again(loop, 1)
    after = loop.snapshot()
    # q, tips, masters, forces, constraints, time: the same values, bit for bit (the last
    # solve's status and time are the dead process's, not part of the state)
    for part in ("time", "steps", "robots", "masters", "constraints", "params"):
        assert getattr(after, part) == getattr(before, part), part
    assert after.solver.failed_solves == before.solver.failed_solves
    assert loop.paused and loop.stats().rate_hz == 0.0
    loop.resume()
    assert wait_for(lambda: loop.snapshot().steps > before.steps + 50, timeout=5.0)
    assert loop.snapshot().master(name).position == tuple((p0 + [0.02, 0.0, 0.01]).tolist())


def test_a_running_restart_continues_from_the_last_snapshot_without_a_jump(loop):
    name = loop.snapshot().masters[0].name
    robot = loop.snapshot().master(name).robot
    p0 = np.array(loop.snapshot().master(name).position)
    loop.set_master_pose(name, p0 + [0.03, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])  # the tool moves ~15 mm
    time.sleep(0.1)
    kill(loop)
    assert wait_for(lambda: loop.control().state != "running", timeout=5.0)
    last = loop.snapshot()  # the last state the parent saw
    assert running_again(loop, 1)
    first = loop.snapshot()
    assert first.steps >= last.steps  # never back in time: no shown step integrated again
    # the tool moves at most a few mm per snapshot period: no jump between the two states
    gap = np.linalg.norm(np.subtract(first.robot(robot).tip.position, last.robot(robot).tip.position))
    assert gap < 2e-3 * max(1, (first.steps - last.steps) / 17), gap
    assert first.master(name).position == tuple((p0 + [0.03, 0.0, 0.0]).tolist())  # the pose was sent again


def test_commands_while_restarting_are_refused_with_a_retry_time(loop):
    kill(loop)
    assert wait_for(lambda: loop.control().state != "running", timeout=5.0)
    try:
        loop.set_params(beta=0.2)
    except LoopUnavailable as exc:
        assert exc.retry_after == pytest.approx(1.0) and "restarting" in str(exc) and "SIGKILL" in str(exc)
    else:  # the restart (~0.1 s) may already be done: then the command was applied
        assert loop.snapshot().params.beta == 0.2
    assert running_again(loop, 1)


def test_three_deaths_within_a_minute_fail_the_loop_until_a_reset(loop):
    for n in range(1, 3):
        kill(loop)
        assert running_again(loop, n)
    kill(loop)
    assert wait_for(lambda: loop.control().state == "failed", timeout=5.0)
    st = loop.control()
    assert st.restarts == 2 and "3 times within 60 s" in st.last_error and st.pid is None
    with pytest.raises(LoopUnavailable, match="failed.*reset") as err:
        loop.set_params(beta=0.2)
    assert err.value.retry_after is None and err.value.status.state == "failed"
    assert loop.stats().rate_hz == 0.0
    time.sleep(0.3)
    assert loop.control().state == "failed"  # nothing restarts it by itself
    loop.reset()
    assert loop.control().state == "running" and loop.control().restarts == 3
    assert loop.snapshot().steps < 500  # from the scene's start
    assert wait_for(lambda: loop.snapshot().steps > 100, timeout=5.0)


def test_a_process_that_stops_answering_is_killed_and_restarted(loop):
    pid = kill(loop, signal.SIGSTOP)
    try:
        assert wait_for(lambda: loop.stats().rate_hz == 0.0, timeout=3.0)  # not stale while it hangs
        assert running_again(loop, 1, timeout=HANG_AFTER + 10.0)
        assert "did not answer" in loop.control().last_error
    finally:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_a_crash_in_one_session_leaves_another_running():
    a = ProcessLoop(load_scene(SCENE)).start()
    b = ProcessLoop(load_scene(SCENE)).start()
    try:
        pid_b = b.control().pid
        steps_b = b.snapshot().steps
        kill(a)
        assert running_again(a, 1)
        assert wait_for(lambda: b.snapshot().steps > steps_b + 300, timeout=5.0)
        assert b.control().state == "running" and b.control().restarts == 0 and b.control().pid == pid_b
    finally:
        a.stop()
        b.stop()
