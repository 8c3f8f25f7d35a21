"""A remote robot's measurement as the session's state (app/sim/measured.py): q set, Problem (6) solved
at it, integrated from the setpoint between measurements; bit for bit against the readable period and
through a recording's ``replay --check``."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from app.recording.check import check_recording
from app.recording.stepped import McapRecording
from app.sim import commands
from app.sim.errors import InputError
from app.sim.measured import SetMeasuredJoints, measured_joints
from app.sim.scene import parse_scene
from app.sim.session import Session

from .reference_session import ReferenceSession, reference_row

ROOT = Path(__file__).resolve().parents[3]
LEFT = "psm_left"


@pytest.fixture
def s() -> Session:
    return Session(parse_scene(tomllib.loads((ROOT / "scenes" / "dvrk_peg_transfer.toml").read_text())))


def offset(s, k: int) -> np.ndarray:
    """A measurement near home that differs from the setpoint (a real arm lags its command)."""
    return s.rig.q_home[0] + 1e-4 * math.sin(0.05 * k) * np.arange(1, s.robots[0].n + 1)


def drive(x, k: int, every: int = 10) -> None:
    """Period k of a 1 kHz loop with a 100 Hz arm (a measurement every ``every`` periods) and a moving master."""
    if k % every == 0:
        x.set_measured_joints(LEFT, offset(x, k), jaw=0.3 + 0.001 * k, stamp=1e-3 * k)
    x.set_master_pose("left", np.array(x.scene.masters[0].start.position) + [0.00002 * k, 0, -0.00001 * k],
                      (1.0, 0.0, 0.0, 0.0))
    x.step(1)


def test_q_after_a_measurement_is_the_measurement_plus_one_period_of_q_dot(s):
    s.set_master_pose("left", np.array(s.scene.masters[0].start.position) + [0.003, 0, 0], (1.0, 0.0, 0.0, 0.0))
    s.step(5)
    m = offset(s, 7)
    s.set_measured_joints(LEFT, m)
    assert np.array_equal(s.q[0], m) and np.allclose(s.kins[0].tip.t, s.robots[0].kinematics(m).tip.t, atol=0)
    s.step(1)
    q_dot = np.asarray(s.last.q_dot[0])
    assert np.linalg.norm(q_dot) > 1e-3  # the master pulls: a real step, not a hold
    assert np.array_equal(s.q[0], m + s.params.dt * q_dot)
    s.step(1)  # no measurement: integrated from the last setpoint
    assert np.array_equal(s.q[0], m + s.params.dt * q_dot + s.params.dt * np.asarray(s.last.q_dot[0]))


def test_a_measurement_and_the_periods_between_equal_the_readable_period_bit_for_bit(s):
    b = ReferenceSession(s.scene)
    row = np.empty(s.period_layout.size)
    for k in range(600):
        for x in (s, b):
            drive(x, k)
        s.period_row(row)
        ref = reference_row(b)
        ref[s.period_layout.head.solve_time] = row[s.period_layout.head.solve_time]
        assert ((row == ref) | (np.isnan(row) & np.isnan(ref))).all(), k
    assert s.masters["left"].jaw == b.masters["left"].jaw != 0.3


def test_the_measured_jaw_is_the_jaw_the_period_moves_from(s):
    s.set_jaw("left", 0.9)
    s.set_measured_joints(LEFT, s.rig.q_home[0], jaw=0.2)
    assert s.masters["left"].jaw == 0.2
    s.step(1)
    assert 0.2 < s.masters["left"].jaw <= 0.2 + s.scene.jaw_rate * s.params.dt + 1e-15


@pytest.mark.parametrize("build, match", [
    (lambda s: measured_joints(s.rig, "psm_middle", s.rig.q_home[0]), "unknown robot 'psm_middle'"),
    (lambda s: measured_joints(s.rig, LEFT, [0.0] * 4), "measured_js.position: expected 6 numbers, got 4"),
    (lambda s: measured_joints(s.rig, LEFT, [math.nan] + [0.0] * 5), "measured_js.position: every value must be"),
    (lambda s: measured_joints(s.rig, LEFT, s.rig.q_home[0], jaw=math.inf), "jaw/measured_js.position: expected a"),
    (lambda s: measured_joints(s.rig, LEFT, s.rig.q_home[0], stamp="now"), "measured_js.header.stamp"),
])
def test_bad_measurements_are_refused_at_build_naming_the_field(s, build, match):
    with pytest.raises(InputError, match=match):
        build(s)


def test_a_jaw_past_its_range_is_clamped_and_the_command_round_trips_through_json(s):
    lo, hi = s.rig.jaw_range(0)
    c = measured_joints(s.rig, LEFT, s.rig.q_home[0], jaw=hi + 1.0, stamp=12.5)
    assert c.jaw == hi and isinstance(c, SetMeasuredJoints)
    assert commands.from_json(c.to_json()) == c
    assert commands.from_json(measured_joints(s.rig, LEFT, s.rig.q_home[0]).to_json()).jaw is None


def test_a_recording_of_a_remote_session_replays_bit_for_bit(s, tmp_path):
    rec = McapRecording(s, tmp_path / "remote.mcap")
    for k in range(300):
        drive(s, k)
    rec.close()
    result = check_recording(tmp_path / "remote.mcap")
    assert result.ok, result
    assert result.messages > 0
