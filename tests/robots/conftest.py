"""Shared fixtures for the robots tests: the two models and a finite-difference oracle."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

import robots
from robots import Robot

H = 1e-6  # central-difference step (rad or m)


@pytest.fixture(scope="module")
def psm() -> Robot:
    return robots.psm()


@pytest.fixture(scope="module")
def smartarm() -> Robot:
    return robots.smartarm()


def vee_rate(R_plus: np.ndarray, R_minus: np.ndarray, R: np.ndarray, h: float) -> np.ndarray:
    """Angular velocity w from S(w) = R_dot R^T, with R_dot by central differences."""
    W = (R_plus - R_minus) / (2 * h) @ R.T
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2


def finite_difference_jacobians(robot: Robot, q: np.ndarray, h: float = H) -> dict[str, np.ndarray]:
    """Central differences of the Robot's own FK outputs, one column per joint.

    Quaternions at q +- h e_i are put on the same hemisphere as r(q) first (sign
    continuity); angular rows come from R_dot R^T.
    """
    k0 = robot.kinematics(q)
    cols: dict[str, list[np.ndarray]] = {}

    def add(name: str, col: np.ndarray) -> None:
        cols.setdefault(name, []).append(col)

    for i in range(robot.n):
        dq = np.zeros(robot.n)
        dq[i] = h
        kp, km = robot.kinematics(q + dq), robot.kinematics(q - dq)
        rp, rm = kp.rotation.r, km.rotation.r
        rp = rp if rp @ k0.rotation.r >= 0 else -rp
        rm = rm if rm @ k0.rotation.r >= 0 else -rm
        d = lambda f: (f(kp) - f(km)) / (2 * h)  # noqa: E731
        add("J_t", d(lambda k: k.tip.t))
        add("J_r", (rp - rm) / (2 * h))
        add("J6_w", vee_rate(kp.tip_R, km.tip_R, k0.tip_R, h))
        add("J_l", d(lambda k: k.shaft.line.l))
        add("J_m", d(lambda k: k.shaft.line.m))
        add("J_a", d(lambda k: k.shaft.a.t))
        add("J_b", d(lambda k: k.shaft.b.t))
        for name in robot.frame_names:
            add(f"{name}:v", d(lambda k: k.frames[name][0]))
            add(f"{name}:w", vee_rate(kp.frames[name][1], km.frames[name][1], k0.frames[name][1], h))
    return {k: np.column_stack(v) for k, v in cols.items()}


def assert_jacobians_match_fd(robot: Robot, q: np.ndarray, tol: float = 1e-6) -> None:
    """Every Jacobian of robot.kinematics(q) equals central differences of its FK."""
    k = robot.kinematics(q)
    fd = finite_difference_jacobians(robot, q)
    pairs = {
        "J_t": k.tip.J_t,
        "J_r": k.rotation.J_r,
        "J6_w": k.J6_tip[3:],
        "J_l": k.shaft.line.J_l,
        "J_m": k.shaft.line.J_m,
        "J_a": k.shaft.a.J_t,
        "J_b": k.shaft.b.J_t,
    }
    np.testing.assert_allclose(k.J6_tip[:3], k.tip.J_t, atol=0, rtol=0)
    for name in robot.frame_names:
        pairs[f"{name}:v"] = k.frames[name][2][:3]
        pairs[f"{name}:w"] = k.frames[name][2][3:]
    for name, J in pairs.items():
        assert J.shape == fd[name].shape, name
        err = np.abs(J - fd[name]).max()
        assert err <= tol, f"{robot.name} {name}: max |J - FD| = {err:.3g} at q = {q.tolist()}"


@pytest.fixture
def jacobians_match_fd() -> Callable[..., None]:
    return assert_jacobians_match_fd


def random_configurations(robot: Robot, count: int, seed: int, margin: float = 1e-3) -> np.ndarray:
    """count configurations uniformly within the limits (shrunk by margin, for FD; a joint
    without limits, a continuous one, in [-2 pi, 2 pi])."""
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(robot.q_min, -2 * np.pi), np.minimum(robot.q_max, 2 * np.pi)
    return rng.uniform(lo + margin, hi - margin, size=(count, robot.n))


@pytest.fixture
def configurations() -> Callable[..., np.ndarray]:
    return random_configurations
