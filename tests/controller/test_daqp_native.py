"""DAQP's C entry point called from compiled code against DAQP's Python binding."""

from __future__ import annotations

import daqp
import numpy as np
import pytest

from controller import JointLimits, PointToPlane, QPParameters, Target, TeleopQP, daqp_native

from .chain import Arm7
from .test_gi import INF, random_qp


def binding(H, f, A, b, lb, ub):
    """daqp.solve with the settings of the compiled call: (x or None, exit flag)."""
    N, m = len(f), len(b)
    x, _, flag, _ = daqp.solve(H, f, A, np.concatenate([ub, b]), np.concatenate([lb, np.full(m, -INF)]),
                               np.zeros(N + m, dtype=np.int32), primal_tol=daqp_native.PRIMAL_TOL)
    return (np.array(x) if flag >= 1 else None), flag


def test_the_compiled_call_is_in_use():
    assert daqp_native.AVAILABLE, daqp_native.REASON


@pytest.mark.parametrize("seed", range(6))
def test_compiled_call_equals_the_binding_on_random_qps_feasible_and_infeasible(seed):
    rng = np.random.default_rng(100 + seed)
    feasible = infeasible = 0
    for _ in range(150):
        N, m = int(rng.integers(2, 20)), int(rng.integers(0, 30))
        H, f, A, b, lb, ub = random_qp(rng, N, m, 10 ** rng.uniform(-6, 0))
        x = np.full(N, np.nan)
        flag = daqp_native.solve_daqp(H, f, A, np.concatenate([ub, b]), np.concatenate([lb, np.full(m, -INF)]),
                                      x, np.zeros(N + m), daqp_native.structs(N, m))
        x_ref, flag_ref = binding(H, f, A, b, lb, ub)
        assert (flag >= 1) == (flag_ref >= 1), (flag, flag_ref)
        if x_ref is None:
            infeasible += 1
            continue
        feasible += 1
        assert np.max(np.abs(x - x_ref)) <= 1e-12 * (1 + np.max(np.abs(x_ref)))
    assert feasible > 20 and infeasible > 20


def board_qp(arm, solver="daqp"):
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    board = PointToPlane("board", 0, [0, 0, 1], float(k.tip.t[2]) - 0.01, 0.002)
    lim = JointLimits(arm.q_min, arm.q_max, arm.qd_max)
    return TeleopQP([7], [np.full(7, 0.01)], [lim], [board], QPParameters(), solver=solver), q, k


def test_python_binding_fallback_gives_the_same_steps(monkeypatch):
    """With the compiled call switched off the QP solves through daqp.solve: same q_dot."""
    arm = Arm7()
    (fast, q1, k0), (slow, q2, _) = board_qp(arm), board_qp(arm)
    for i in range(200):
        target = [Target(k0.tip.t + 0.03 * np.array([np.sin(i / 30), 0.0, -1.0]), k0.rotation.r)]
        r1 = fast.step([q1], [arm.kinematics(q1)], target)
        with monkeypatch.context() as mp:
            mp.setattr(daqp_native, "AVAILABLE", False)
            r2 = slow.step([q2], [arm.kinematics(q2)], target)
        assert r1.ok and r2.ok, (r1.status, r2.status)
        np.testing.assert_allclose(r1.q_dot[0], r2.q_dot[0], rtol=0, atol=1e-12)
        q1, q2 = r1.q_next[0], r2.q_next[0]
    assert np.max(np.abs(q1 - arm.q_home)) > 0.01  # it moved


def test_infeasible_problem_holds_still_with_daqps_verdict():
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    z = float(k.tip.t[2])
    up = PointToPlane("up", 0, [0, 0, 1], z + 0.05, 0.0)
    down = PointToPlane("down", 0, [0, 0, -1], -(z - 0.05), 0.0)
    qp = TeleopQP([7], [np.full(7, 0.01)], [None], [up, down], QPParameters(eta_d=100.0))
    res = qp.step([q], [k], [Target(k.tip.t, k.rotation.r)])
    assert not res.ok and res.status == "QP failed (daqp: infeasible): holding still"
    np.testing.assert_array_equal(res.q_dot[0], np.zeros(7))
    np.testing.assert_array_equal(res.q_next[0], q)
