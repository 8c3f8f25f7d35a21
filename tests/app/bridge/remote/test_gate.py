"""The arm's gate (``app.bridge.remote.gate``) against §2 of issue 26: handshake, arm state
changes, stale and bad measurements, the latch only the operator clears. Times are passed in (s)."""

from __future__ import annotations

import math

import pytest

from app.bridge.remote.gate import (
    JUMP_NOISE,
    JUMP_SLACK,
    STALE_AFTER,
    STATE_TIMEOUT,
    ArmGate,
    ConnectRefused,
    MeasurementCheck,
    Sample,
)

NAMES = ("outer_yaw", "outer_pitch", "outer_insertion")
QD_MAX = (1.0, 2.0, 0.1)  # rad/s, rad/s, m/s


def sample(q, stamp, received=None, names=NAMES):
    return Sample(tuple(q), tuple(names), stamp, stamp if received is None else received)


def ready_gate(t=0.0) -> ArmGate:
    gate = ArmGate(MeasurementCheck(NAMES, QD_MAX, "/PSM1/measured_js"))
    gate.state("ENABLED", True, t)
    assert gate.measured(sample([0.0, 0.0, 0.1], t)) is None
    assert gate.reengage(t) is None
    assert gate.permits(t) is None
    return gate


def test_nothing_is_permitted_before_the_operator_engages_even_when_all_is_well():
    gate = ArmGate(MeasurementCheck(NAMES, QD_MAX, "/PSM1/measured_js"))
    gate.state("ENABLED", True, 0.0)
    gate.measured(sample([0.0, 0.0, 0.1], 0.0))
    assert "not engaged" in gate.permits(0.0)
    assert gate.reengage(0.0) is None and gate.permits(0.001) is None


@pytest.mark.parametrize("state,homed,word", [("DISABLED", True, "DISABLED"), ("FAULT", True, "FAULT"),
                                              ("PAUSED", True, "PAUSED"), ("ENABLED", False, "not homed")])
def test_an_arm_not_enabled_and_homed_holds_at_once_and_stays_held(state, homed, word):
    gate = ready_gate()
    gate.state(state, homed, 0.004)
    why = gate.permits(0.004)
    assert why is not None and word in why
    assert gate.held_at == 0.004  # at the state message itself, not a period later
    assert gate.reengage(0.005) is not None  # still not ENABLED and homed: the operator cannot engage
    gate.state("ENABLED", True, 0.006)
    gate.measured(sample([0.0, 0.0, 0.1], 0.006))
    assert gate.permits(0.007) == why  # ENABLED again resumes nothing by itself
    assert gate.reengage(0.007) is None and gate.permits(0.007) is None


def test_an_operating_state_that_stops_arriving_holds_past_its_timeout():
    gate = ready_gate()
    for k in range(1, 40):  # measured_js keeps coming at 100 Hz, operating_state does not
        t = 0.01 * k * 8
        gate.measured(sample([0.0, 0.0, 0.1], t))
        if t <= STATE_TIMEOUT:
            assert gate.permits(t) is None
        else:
            assert "operating_state not received" in gate.permits(t)
            break
    else:
        pytest.fail("never held")


def test_stale_measurements_hold_past_the_bound_and_fresh_ones_resume_nothing():
    gate = ready_gate()
    assert gate.permits(STALE_AFTER) is None  # exactly at the bound: still fresh
    why = gate.permits(STALE_AFTER + 1e-6)
    assert why.startswith("measured_js stale") and f"{STALE_AFTER * 1e3:g} ms" in why
    gate.state("ENABLED", True, 0.2)
    assert gate.measured(sample([0.0, 0.0, 0.1], 0.2)) is None
    assert gate.permits(0.2) == why  # latched
    assert gate.reengage(0.2) is None and gate.permits(0.2) is None


def test_at_connect_a_wrong_joint_count_or_names_is_refused_with_topic_and_expected():
    check = MeasurementCheck(NAMES, QD_MAX, "/PSM1/measured_js")
    with pytest.raises(ConnectRefused, match=r"/PSM1/measured_js: 2 joint positions, expected 3 \(outer_yaw"):
        check.at_connect(sample([0.0, 0.0], 0.0))
    with pytest.raises(ConnectRefused, match=r"joints \['a', 'b', 'c'\], expected \['outer_yaw'"):
        check.at_connect(sample([0.0, 0.0, 0.1], 0.0, names=("a", "b", "c")))
    check.at_connect(sample([0.0, 0.0, 0.1], 0.0))  # names may be empty or right
    check.at_connect(sample([0.0, 0.0, 0.1], 0.0, names=()))


@pytest.mark.parametrize("bad,word", [([math.nan, 0.0, 0.1], "not finite"), ([0.0, math.inf, 0.1], "not finite"),
                                      ([0.0, 0.0], "2 joint positions, expected 3")])
def test_a_bad_measurement_holds_with_the_reason_and_is_not_used(bad, word):
    gate = ready_gate()
    why = gate.measured(sample(bad, 0.01))
    assert word in why and gate.permits(0.01) == why
    assert gate.check.last.position == (0.0, 0.0, 0.1)  # the last good sample is unchanged


def test_wrong_names_hold():
    gate = ready_gate()
    why = gate.measured(sample([0.0, 0.0, 0.1], 0.01, names=("outer_yaw", "outer_pitch", "oops")))
    assert "expected ['outer_yaw'" in why and gate.permits(0.01) == why


def test_a_jump_beyond_velocity_limit_times_interval_holds_and_just_under_does_not():
    dt = 0.01
    allowed = JUMP_SLACK * QD_MAX[2] * dt + JUMP_NOISE  # insertion: 1.5 x 0.1 m/s x 10 ms + noise
    gate = ready_gate()
    assert gate.measured(sample([0.0, 0.0, 0.1 + 0.999 * allowed], dt)) is None
    assert gate.permits(dt) is None
    gate = ready_gate()
    why = gate.measured(sample([0.0, 0.0, 0.1 + 1.001 * allowed], dt))
    assert "outer_insertion jumped" in why and f"{allowed:.6g}" in why
    assert gate.permits(dt) == why


def test_duplicated_and_reordered_samples_are_ignored_not_faults():
    gate = ready_gate()
    assert gate.measured(sample([0.0, 0.001, 0.1], 0.02)) is None
    assert gate.measured(sample([0.0, 0.001, 0.1], 0.02, received=0.021)) == "old"  # a duplicate
    assert gate.measured(sample([0.0, 0.0005, 0.1], 0.01, received=0.022)) == "old"  # came late
    assert gate.permits(0.022) is None
    assert gate.check.last.stamp == 0.02


def test_without_a_state_timeout_an_arm_that_says_its_state_on_change_only_is_not_held_for_silence():
    gate = ArmGate(MeasurementCheck(NAMES, QD_MAX, "/PSM1/measured_js"), state_timeout=None)
    gate.state("ENABLED", True, 0.0)
    gate.measured(sample([0.0, 0.0, 0.1], 100.0))
    assert gate.reengage(100.0) is None and gate.permits(100.0) is None


def test_a_link_not_connected_sends_nothing_and_says_so():
    from app.bridge.remote.ros1 import RemoteArm

    arm = RemoteArm("PSM1", NAMES, (-1.0, -1.0, 0.0), (1.0, 1.0, 0.24), QD_MAX)
    assert arm.servo_jp((0.0, 0.0, 0.1), 0.01) == "/PSM1: not connected"
    with pytest.raises(ConnectRefused, match="not connected"):
        arm.request_state("enable")
    with pytest.raises(ValueError, match="unknown; allowed: enable, disable, home"):
        arm.request_state("dance")


def test_a_link_for_an_arm_another_session_holds_is_refused_before_any_ros_call():
    from app.bridge.remote.claims import CLAIMS, ArmClaimed
    from app.bridge.remote.ros1 import RemoteArm

    CLAIMS.claim("ros1", "PSM9", "lab-a")
    try:
        arm = RemoteArm("PSM9", NAMES, (-1.0, -1.0, 0.0), (1.0, 1.0, 0.24), QD_MAX, holder="lab-b")
        with pytest.raises(ArmClaimed, match="held by session 'lab-a'"):
            arm.connect()
        assert CLAIMS.holder("ros1", "PSM9") == "lab-a" and arm.pub == {}
    finally:
        CLAIMS.release("ros1", "PSM9", "lab-a")


def test_a_hold_from_outside_the_checks_latches_keeps_the_first_reason_and_clears_only_on_reengage():
    gate = ready_gate()
    gate.hold("the zenoh router went away", 0.01)
    assert gate.permits(0.01) == "the zenoh router went away" and gate.held_at == 0.01
    gate.hold("another reason", 0.02)
    assert gate.measured(sample([0.0, 0.0, 0.1], 0.02)) is None  # fresh and good: still held
    assert gate.permits(0.02) == "the zenoh router went away"
    assert gate.reengage(0.02) is None and gate.permits(0.02) is None
