"""The compiled Goldfarb-Idnani solver against DAQP and quadprog on random QPs."""

from __future__ import annotations

import daqp
import numpy as np
import pytest
import qpsolvers

from controller import gi
from controller.solvers import make_backend

INF = 1e30


def random_qp(rng, N, m, conditioning=1.0):
    Q = rng.standard_normal((N, N))
    H = Q @ Q.T + conditioning * np.eye(N)
    f = rng.standard_normal(N) * rng.uniform(0.1, 10.0)
    A = rng.standard_normal((m, N))
    b = rng.standard_normal(m) * rng.uniform(0.0, 2.0)
    lb = -rng.uniform(0.05, 2.0, N)
    ub = rng.uniform(0.05, 2.0, N)
    free = rng.random(N) < 0.2
    lb[free], ub[free] = -INF, INF
    return H, f, A, b, lb, ub


def daqp_solve(H, f, A, b, lb, ub):
    N, m = len(f), len(b)
    x, _, flag, _ = daqp.solve(H, f, A, np.concatenate([ub, b]), np.concatenate([lb, np.full(m, -INF)]),
                               np.zeros(N + m, dtype=np.int32), primal_tol=1e-12)
    return (np.asarray(x), True) if flag >= 1 else (None, False)


def objective(H, f, x):
    return 0.5 * x @ H @ x + f @ x


@pytest.mark.parametrize("seed", range(8))
def test_random_qps_match_daqp_feasible_and_infeasible(seed):
    rng = np.random.default_rng(seed)
    feasible = infeasible = 0
    for _ in range(150):
        N = int(rng.integers(2, 20))
        m = int(rng.integers(0, 30))
        H, f, A, b, lb, ub = random_qp(rng, N, m, 10 ** rng.uniform(-6, 0))
        x = np.empty(N)
        status, iterations = gi.solve_qp(H, f, A, b, lb, ub, x)
        x_ref, ok = daqp_solve(H, f, A, b, lb, ub)
        if not ok:
            infeasible += 1
            assert status == gi.INFEASIBLE
            continue
        feasible += 1
        assert status == gi.SOLVED, gi.STATUS[status]
        viol = max(np.max(A @ x - b, initial=0.0), np.max(x - ub), np.max(lb - x))
        assert viol <= 1e-9
        assert objective(H, f, x) <= objective(H, f, x_ref) + 1e-9 * (1 + abs(objective(H, f, x_ref)))
        assert np.max(np.abs(x - x_ref)) <= 1e-6 * (1 + np.max(np.abs(x_ref)))
        assert iterations <= 10 * (N + m) + 10
    assert feasible > 20 and infeasible > 20


def test_matches_quadprog_with_degenerate_rows():
    """Duplicated and parallel rows (a dependent active set) are handled."""
    rng = np.random.default_rng(5)
    solved = 0
    for _ in range(100):
        N = 6
        H, f, A, b, lb, ub = random_qp(rng, N, 5)
        A = np.vstack([A, A[:2], 2 * A[2:3]])  # duplicates and a scaled copy
        b = np.concatenate([b, b[:2], 2 * b[2:3]])
        f = 20 * f  # push the minimum against the rows
        x = np.empty(N)
        status, _ = gi.solve_qp(H, f, A, b, lb, ub, x)
        box_lb, box_ub = np.maximum(lb, -1e3), np.minimum(ub, 1e3)
        x_ref = qpsolvers.solve_qp(H, f, A, b, lb=box_lb, ub=box_ub, solver="quadprog")
        if x_ref is None:
            assert status != gi.SOLVED
            continue
        assert status == gi.SOLVED
        assert np.max(np.abs(x - x_ref)) <= 1e-6 * (1 + np.max(np.abs(x_ref)))
        solved += 1
    assert solved >= 50  # most of the degenerate problems are solvable: the comparison ran


def test_unconstrained_minimum_and_failures():
    H = np.diag([2.0, 4.0])
    f = np.array([-2.0, 4.0])
    x = np.empty(2)
    none = np.zeros((0, 2))
    assert gi.solve_qp(H, f, none, np.zeros(0), np.full(2, -INF), np.full(2, INF), x) == (gi.SOLVED, 0)
    assert x == pytest.approx([1.0, -1.0], abs=1e-15)
    # box: x1 <= 0.5 active
    gi.solve_qp(H, f, none, np.zeros(0), np.full(2, -INF), np.array([0.5, INF]), x)
    assert x == pytest.approx([0.5, -1.0], abs=1e-15)
    # infeasible: x1 <= -1 and x1 >= 0
    status, _ = gi.solve_qp(H, f, np.array([[1.0, 0.0]]), np.array([-1.0]), np.array([0.0, -INF]),
                            np.full(2, INF), x)
    assert status == gi.INFEASIBLE
    assert gi.solve_qp(np.diag([1.0, -1.0]), f, none, np.zeros(0), np.full(2, -INF), np.full(2, INF),
                       x)[0] == gi.NOT_CONVEX
    assert gi.solve_qp(H, np.array([np.nan, 0.0]), none, np.zeros(0), np.full(2, -INF), np.full(2, INF),
                       x)[0] == gi.NOT_FINITE


def test_backend_reports_failures_as_status():
    backend = make_backend("gi")
    sol = backend.solve(np.eye(2), np.zeros(2), np.array([[1.0, 0.0]]), np.array([-1.0]),
                        np.array([0.0, -INF]), np.full(2, INF))
    assert sol.x is None and sol.status == "gi: infeasible"
    sol = backend.solve(np.eye(2), np.array([1.0, -1.0]), np.zeros((0, 2)), np.zeros(0),
                        np.full(2, -INF), np.full(2, INF))
    assert sol.status == "solved" and sol.x == pytest.approx([-1.0, 1.0])
