"""Problem (6) assembled, solved and booked in compiled calls.

Inputs of every entry point (the tables are named in ``layout``, the step buffer
segments in ``step_buffers``):

    out       fresh output (``out_size``): q_dot, q_next, t_tilde, r_tilde, D, feature
    buf       the QP's step buffer (its problem, and the discretization feedback)
    q         (N,) joint positions; targets (7 p,): t_d (3), r_d (4) of each robot
    blocks    the robots' kinematics blocks, concatenated
    robots    robot table; gains: robot gains; joints: joint table
    kinds     row kinds; rows: row values (the program of the enabled VFI rows)
    settings  ALPHA, ETA, ETA_D, DT, REG, INF
    predict   the rows are those of the last step (their predictions may be used)
    remember  store each row's prediction for the next step (``discretization="predictive"``)

``assemble`` writes H, f, the bounds and the VFI rows W q_dot <= w into buf;
``finish`` writes out and the predictions. ``step_gi`` runs both around ``gi.solve_qp``
in one call; ``daqp_native.step_daqp`` the same around DAQP's C solver;
``assemble_step`` + a Python backend + ``finish_step`` serve every other solver.
The math: ``tasks`` (objective), ``assembly`` (dampers, rows (4), (5), predictions),
``constraints`` (D, J, zeta of each row, one kernel per geometry).
"""

from __future__ import annotations

import numpy as np

from . import step_buffers
from ._jit import jit
from .assembly import all_finite, joint_bounds_into, predictions_into, robot_objective_into, vfi_inequalities_into
from .constraints import measure_rows
from .gi import solve_qp
from .layout import (
    ALPHA,
    DT,
    ETA,
    ETA_D,
    GAIN_LIMIT,
    GAIN_WEIGHT,
    INF,
    J_R,
    J_T,
    JOINT_LAMBDA,
    JOINT_Q_MAX,
    JOINT_Q_MIN,
    JOINT_QD_MAX,
    REG,
    ROBOT_COL,
    ROBOT_N,
    ROW_D_SAFE,
    ROW_D_SAFE_DOT,
    ROW_SIGN,
    TIP_R,
    TIP_T,
)
from .rows import robot_block
from .step_buffers import fill, segment


def out_size(N: int, m: int, p: int) -> int:
    """Length of ``out``: q_dot (N), q_next (N), t_tilde (3 p), r_tilde (4 p), D (m), feature (m)."""
    return 2 * N + 7 * p + 2 * m


def out_views(dofs: list[int], m: int) -> tuple:
    """Slices of ``out``: (q_dot per robot, q_next per robot, t_tilde, r_tilde, D, feature)."""
    N, p = int(sum(dofs)), len(dofs)
    c = np.concatenate([[0], np.cumsum(dofs)]).astype(int)
    q_dot = tuple(slice(int(a), int(b)) for a, b in zip(c[:-1], c[1:]))
    q_next = tuple(slice(N + s.start, N + s.stop) for s in q_dot)
    o = 2 * N
    return (q_dot, q_next, slice(o, o + 3 * p), slice(o + 3 * p, o + 7 * p), slice(o + 7 * p, o + 7 * p + m),
            slice(o + 7 * p + m, o + 7 * p + 2 * m))


@jit
def _problem(buf, N, m):
    """(H, f, W, w, lb, ub) views of the step buffer."""
    bl, bu = segment(buf, step_buffers.BL), segment(buf, step_buffers.BU)
    return (segment(buf, step_buffers.H).reshape(N, N), segment(buf, step_buffers.F),
            segment(buf, step_buffers.W).reshape(m, N), bu[N:], bl[:N], bu[:N])


@jit
def _objective_and_bounds(buf, q, targets, blocks, robots, gains, joints, settings):
    """The objective, the tracking errors and the joint bounds of one step.

    sum_i beta_i F_i into H, f (``tasks``), the errors into T_TILDE, R_TILDE, and the joint limits
    as bounds lb, ub (``JointLimits``; +-INF for a robot without limits).
    """
    N, p = q.shape[0], robots.shape[0]
    H = segment(buf, step_buffers.H).reshape(N, N)
    f = segment(buf, step_buffers.F)
    lb, ub = segment(buf, step_buffers.BL)[:N], segment(buf, step_buffers.BU)[:N]
    t_tilde, r_tilde = segment(buf, step_buffers.T_TILDE), segment(buf, step_buffers.R_TILDE)
    fill(segment(buf, step_buffers.H), 0.0)
    fill(f, 0.0)
    for i in range(p):
        n, c0 = robots[i, ROBOT_N], robots[i, ROBOT_COL]
        V, Jk = robot_block(blocks, robots, i)
        tt, rt = robot_objective_into(H, f, c0, Jk[J_T:J_T + 3], V[TIP_T:TIP_T + 3], targets[7 * i:7 * i + 3],
                                      Jk[J_R:J_R + 4], V[TIP_R:TIP_R + 4], targets[7 * i + 3:7 * i + 7],
                                      joints[c0:c0 + n, JOINT_LAMBDA], settings[ALPHA], settings[ETA],
                                      gains[i, GAIN_WEIGHT], settings[REG])
        t_tilde[3 * i:3 * i + 3] = tt
        r_tilde[4 * i:4 * i + 4] = rt
        k = gains[i, GAIN_LIMIT]
        if k < 0.0:
            for j in range(c0, c0 + n):
                lb[j] = -settings[INF]
                ub[j] = settings[INF]
        else:
            e = c0 + n
            joint_bounds_into(lb, ub, c0, q[c0:e], joints[c0:e, JOINT_Q_MIN], joints[c0:e, JOINT_Q_MAX],
                              joints[c0:e, JOINT_QD_MAX], k)


@jit
def _executed(buf, q):
    """Did the robots execute the last step, ||q - q_next|| <= 0.1 dt ||q_dot_prev||?"""
    step = segment(buf, step_buffers.STEP)[0]
    if step < 0.0:
        return False
    q_next = segment(buf, step_buffers.Q_NEXT)
    e2 = 0.0
    for j in range(q.shape[0]):
        e2 += (q[j] - q_next[j]) ** 2
    return np.sqrt(e2) <= 0.1 * step + 1e-12


@jit
def assemble(buf, q, targets, blocks, robots, gains, joints, kinds, rows, settings, predict):
    """Write Problem (6) into buf; return whether all of it (and q) is finite.

    The rows' predictions are used only when ``predict`` and the robots executed the
    last step (``_executed``; see ``qp`` on the discretization feedback).
    """
    N, m = q.shape[0], kinds.shape[0]
    _objective_and_bounds(buf, q, targets, blocks, robots, gains, joints, settings)
    J = segment(buf, step_buffers.J).reshape(m, N)
    D, zeta, norms = segment(buf, step_buffers.D), segment(buf, step_buffers.ZETA), segment(buf, step_buffers.NORMS)
    measure_rows(J, D, zeta, segment(buf, step_buffers.FEATURE), blocks, robots, kinds, rows)
    pred = segment(buf, step_buffers.PRED)
    if not (predict and _executed(buf, q)):
        fill(pred, np.nan)
    H, f, W, w, lb, ub = _problem(buf, N, m)
    vfi_inequalities_into(W, w, norms, J, D, zeta, rows[:, ROW_D_SAFE], rows[:, ROW_D_SAFE_DOT],
                          rows[:, ROW_SIGN], pred, segment(buf, step_buffers.BOUND), segment(buf, step_buffers.ERR),
                          settings[ETA_D], settings[DT])
    fill(segment(buf, step_buffers.BL)[N:], -settings[INF])
    return all_finite(H, f, W, w, q)


@jit
def finish(out, buf, q, x, dt, remember):
    """Write a step's output and, if ``remember``, what the next step compares with.

    out = [x, q + dt x, t_tilde, r_tilde, D, feature]; if remember, each row's prediction for the
    next step, Q_NEXT = q + dt x and STEP = dt ||x||; else STEP = -1.
    """
    N = q.shape[0]
    t_tilde, r_tilde = segment(buf, step_buffers.T_TILDE), segment(buf, step_buffers.R_TILDE)
    D, feature = segment(buf, step_buffers.D), segment(buf, step_buffers.FEATURE)
    p3, p4, m = t_tilde.shape[0], r_tilde.shape[0], D.shape[0]
    s = 0.0
    for j in range(N):
        out[j] = x[j]
        out[N + j] = q[j] + dt * x[j]
        s += x[j] * x[j]
    o = 2 * N
    out[o:o + p3] = t_tilde
    out[o + p3:o + p3 + p4] = r_tilde
    o += p3 + p4
    out[o:o + m] = D
    out[o + m:o + 2 * m] = feature
    step = segment(buf, step_buffers.STEP)
    if not remember:
        step[0] = -1.0
        return
    J = segment(buf, step_buffers.J).reshape(m, N)
    predictions_into(segment(buf, step_buffers.PRED), segment(buf, step_buffers.BOUND), J, D,
                     segment(buf, step_buffers.ZETA), x, segment(buf, step_buffers.NORMS), dt)
    segment(buf, step_buffers.Q_NEXT)[:] = out[N:2 * N]
    step[0] = dt * np.sqrt(s)


@jit
def hold(out, buf, q, dt):
    """``finish`` with x = 0 and nothing remembered: the robots hold still."""
    x = segment(buf, step_buffers.X)
    fill(x, 0.0)
    finish(out, buf, q, x, dt, False)


@jit
def step_gi(out, buf, q, targets, blocks, robots, gains, joints, kinds, rows, settings, predict, remember):
    """``assemble``, ``gi.solve_qp`` and ``finish`` in one call.

    Returns (finite, status): finite False for non-finite problem data; status a
    ``gi`` status (0 solved). On any failure x = 0: the robots hold still.
    """
    if not assemble(buf, q, targets, blocks, robots, gains, joints, kinds, rows, settings, predict):
        hold(out, buf, q, settings[DT])
        return False, 0
    H, f, W, w, lb, ub = _problem(buf, q.shape[0], kinds.shape[0])
    x = segment(buf, step_buffers.X)
    status, _ = solve_qp(H, f, W, w, lb, ub, x)
    if status != 0:
        fill(x, 0.0)
    finish(out, buf, q, x, settings[DT], remember)
    return True, status


@jit
def assemble_step(out, buf, q, targets, blocks, robots, gains, joints, kinds, rows, settings, predict):
    """``assemble`` for a solver called from Python; False for non-finite data.

    After False, out holds x = 0. The solver writes its solution into the step buffer's X, then
    ``finish_step``.
    """
    if assemble(buf, q, targets, blocks, robots, gains, joints, kinds, rows, settings, predict):
        return True
    hold(out, buf, q, settings[DT])
    return False


@jit
def finish_step(out, buf, q, dt, remember):
    """``finish`` with the step buffer's X as the solution."""
    finish(out, buf, q, segment(buf, step_buffers.X), dt, remember)
