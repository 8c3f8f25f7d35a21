"""The dVRK's trajectory_j ratio (``scripted.trajectory_ratio``): a joint move under ratio k takes the
time of the trapezoidal profile with the scene's [motion] joint limits times k, every joint arriving
together; bad ratios are refused and change nothing."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from app.sim import scripted
from app.sim.errors import InputError
from app.sim.scene import parse_scene
from app.sim.session import Session

ROOT = Path(__file__).resolve().parents[3]
LEFT = "psm_left"


@pytest.fixture
def s() -> Session:
    return Session(parse_scene(tomllib.loads((ROOT / "scenes" / "dvrk_peg_transfer.toml").read_text())))


def rest_to_rest(L: float, v: float, a: float) -> float:
    """T of a rest-to-rest trapezoid (a triangle when short): v' = min(v, sqrt(L a)), T = L / v' + v' / a."""
    if L == 0.0:
        return 0.0
    peak = min(v, math.sqrt(L * a))
    return L / peak + peak / a


def duration(s: Session, q1) -> float:
    """Session time from a move_jp to q1 until it is no longer busy."""
    s.move_jp(LEFT, q1)
    t0, dt = s.t, s.scene.controller.dt
    while s.drivers[0].busy:
        s.step(10)
    return s.t - t0 - dt  # the period that finished the move


@pytest.mark.parametrize("k", [1.0, 0.5, 0.2])
def test_a_joint_move_under_ratio_k_takes_the_profile_time_of_k_times_the_limits(s, k):
    s.apply(scripted.trajectory_ratio(s.scene, LEFT, k))
    q0 = np.array(s.arrays.joints(0))
    q1 = q0 + np.array([0.1, -0.05, 0.01, 0.2, 0.0, 0.0])
    r, m = s.robots[0], s.scene.motion
    T = max(rest_to_rest(abs(d), k * m.joint_velocity * qd, k * m.joint_acceleration * qd)
            for d, qd in zip(q1 - q0, r.qd_max))
    assert duration(s, q1) == pytest.approx(T, abs=10 * s.scene.controller.dt + 1e-9)


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5, float("nan"), True, "half"])
def test_a_bad_ratio_is_refused_naming_the_value(s, bad):
    with pytest.raises(InputError, match="is not a ratio; allowed: a number in"):
        scripted.trajectory_ratio(s.scene, LEFT, bad)
    assert s.drivers[0].ratio == 1.0


def test_the_ratio_survives_a_checkpoint(s):
    s.apply(scripted.trajectory_ratio(s.scene, LEFT, 0.25))
    assert scripted.RobotDriver.load(s.drivers[0].dump()).ratio == 0.25
