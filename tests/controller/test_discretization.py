"""The VFI rows' discretization error and its margin, against the math (``controller.qp``).

A step q+ = q + dt q_dot moves a row's D by dt J q_dot plus the second-order error
eps = (dt^2 / 2) q_dot^T (d^2 D / dq^2) q_dot + O(dt^3). The rows' feedback e = eps_k + sign |eps_k - eps_(k-1)|
(``assembly.feedback``) leaves the discrete closed loop a residual no worse than the error's
second difference, so the excess past D_safe is at most max |eps_(k+1) - 2 eps_k + eps_(k-1)| / (eta_d dt).
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.assembly import feedback

from .test_compiled import psm_pair
from .test_geometries import configurations, one_of_each

DT = 1e-3


def rows_at(c, arms, qs):
    m = c.measure([a.kinematics(q) for a, q in zip(arms, qs)])
    return m.D, m.J, m.labels


def split(x, arms):
    out, o = [], 0
    for a in arms:
        n = len(a.q_min)
        out.append(x[o:o + n])
        o += n
    return out


@pytest.mark.parametrize("index", range(8))
def test_step_error_is_the_second_order_term(index):
    """D(q + dt q_dot) - D(q) - dt J q_dot equals (dt^2/2) q_dot^T H q_dot (H by central differences
    of J along q_dot) to O(dt^3), for every geometry, at joint speeds of 1 rad/s (0.1 m/s for the
    insertion); halving dt quarters it."""
    arms = psm_pair()
    rng = np.random.default_rng(100 + index)
    checked = 0
    for qs, kins in configurations(arms, 12, seed=index):
        c = one_of_each(kins)[index]
        q = np.concatenate(qs)
        qd = rng.uniform(-1.0, 1.0, q.size) * np.tile([1.0, 1.0, 0.1, 1.0, 1.0, 1.0], len(arms))
        D0, J0, lab0 = rows_at(c, arms, split(q, arms))
        s = 1e-6
        _, Jp, labp = rows_at(c, arms, split(q + s * qd, arms))
        _, Jm, labm = rows_at(c, arms, split(q - s * qd, arms))
        D1, _, lab1 = rows_at(c, arms, split(q + DT * qd, arms))
        D2, _, lab2 = rows_at(c, arms, split(q + 0.5 * DT * qd, arms))
        if not (lab0 == labp == labm == lab1 == lab2):
            continue  # a closest feature switched within the step: D is not smooth there
        curvature = (Jp @ qd - Jm @ qd) / (2 * s)  # q_dot^T H q_dot
        eps = D1 - D0 - DT * (J0 @ qd)
        eps_half = D2 - D0 - 0.5 * DT * (J0 @ qd)
        second = 0.5 * DT ** 2 * curvature
        scale = np.abs(D0) + 1e-3
        np.testing.assert_allclose(eps, second, rtol=2e-2, atol=1e-9 * DT ** 2 * np.max(scale))
        big = np.abs(second) > 1e-12
        np.testing.assert_allclose(eps[big] / eps_half[big], 4.0, rtol=5e-2)
        checked += 1
    assert checked >= 6


def closed_loop(eps, eta_d, margin=True):
    """The distance error D_tilde of one row held at its bound, step by step: D_tilde_(k+1) =
    (1 - eta_d dt) D_tilde_k + eps_(k+1) - e_k, with e_k the feedback of the last two errors
    (``feedback``; without margin, e_k = eps_k). Starts on the boundary, D_tilde_0 = 0."""
    d, out = 0.0, [0.0]
    for k in range(1, len(eps) - 1):
        e = feedback(eps[k], eps[k - 1], -1.0) if margin else eps[k]
        d = (1.0 - eta_d * DT) * d + eps[k + 1] - e
        out.append(d)
    return np.array(out)


@pytest.mark.parametrize("shape", ["ramp", "sine", "smooth-random"])
def test_margin_bounds_the_excess_by_the_second_difference(shape):
    """A restricted row at its bound with a second-order error eps_k (the shapes of a tool sliding
    along a shaft: the measured ramp of 2.4e-10 m^2 a step, a sinusoid, a smoothed random walk): with
    the margin, min D_tilde >= -max |second difference of eps| / (eta_d dt); the feedback without it
    lags one step and the excess reaches the first difference's |Delta eps| / (eta_d dt)."""
    eta_d, n = 10.0, 4000
    k = np.arange(n)
    if shape == "ramp":
        eps = 8.7e-9 - 2.4e-10 * k
    elif shape == "sine":
        eps = 8e-9 * np.sin(2 * np.pi * k / 700.0)
    else:
        rng = np.random.default_rng(3)
        eps = np.convolve(rng.standard_normal(n + 400), np.hanning(400), mode="valid")[:n] * 1e-10
    bound = np.max(np.abs(np.diff(eps, 2))) / (eta_d * DT)
    with_margin = closed_loop(eps, eta_d)
    plain = closed_loop(eps, eta_d, margin=False)
    assert with_margin.min() >= -bound - 1e-20
    lag = np.max(np.abs(np.diff(eps))) / (eta_d * DT)
    assert plain.min() <= -0.5 * lag  # the one-step lag accumulates (about 1/(eta_d dt) of it)
    assert -with_margin.min() <= 0.05 * -plain.min()


def test_feedback_moves_to_the_safe_side():
    """e = eps + sign |eps - last|: down for a restricted zone, up for a safe zone; eps alone
    without a last error; 0 without eps."""
    assert feedback(3e-9, 5e-9, -1.0) == pytest.approx(1e-9, abs=1e-24)
    assert feedback(3e-9, 5e-9, 1.0) == pytest.approx(5e-9, abs=1e-24)
    assert feedback(-3e-9, -1e-9, -1.0) == pytest.approx(-5e-9, abs=1e-24)
    assert feedback(2e-9, np.nan, -1.0) == 2e-9
    assert feedback(np.nan, 1e-9, 1.0) == 0.0
