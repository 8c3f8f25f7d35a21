"""Problem (6) assembled in one compiled call: objective, joint bounds and VFI rows.

``assemble`` reads every robot's flat kinematics block (``layout``) and a
constraint *program*, one row per VFI inequality:

    kind  primitive pair                      params (8 per row)
    PLANE    tip of a - plane n + eps d          n (3), d, n_dot (3), d_dot   signed, m
    POINT    tip of a - workspace point p        p (3), p_dot (3)             squared, m^2
    LINE_POINT shaft line of a - point p         p (3), p_dot (3)             squared (entry sphere)
    TIP_TIP  tip of a - tip of b                 -                            squared
    SHAFT_SHAFT segment of a - segment of b     which segments (2): 0 shaft, 1 wrist   squared, closest feature

and writes the same H, f, W, w, lb, ub the reference assembly in ``qp`` builds
from the constraint objects (a test checks them equal), by calling the same
compiled pieces: ``tasks`` for F_i, ``distances`` for D, J and zeta (eq. 3),
``assembly`` for the dampers and rows (4), (5). Nothing here allocates Python
objects per row, so a two-robot step costs a few microseconds.

Entry points (all write into a reused ``Workspace`` array and a fresh ``out``):
``assemble_and_solve`` (assembly, ``gi.solve_qp`` and ``finish`` in one call: the
default), ``assemble_into`` + an outside solver + ``finish`` (DAQP, PIQP, qpsolvers).
``finish`` stores each row's one-step prediction for the discretization feedback.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._jit import jit
from .assembly import (all_finite, joint_bounds_into, point_plane_rows, predictions_into, robot_objective_into,
                       vfi_inequalities_into)
from .distances import line_from_points, point_line_gradient, point_point_gradient, segment_pair_kernel
from .dq import Array
from .gi import solve_qp
from .layout import ROWS, VALUES

PLANE, POINT, LINE_POINT, TIP_TIP, SHAFT_SHAFT = range(5)
PARAMS = 8
SEGMENT_END_TOLERANCE = 1e-9
"""Closest-point parameter within this of 0 or 1 counts as a segment end (as ``ShaftToShaft``)."""


class Program(NamedTuple):
    """The enabled VFI rows of a step, as arrays (m rows)."""

    kind: Array  # (m,) int64
    robot_a: Array  # (m,) int64
    robot_b: Array  # (m,) int64, = robot_a for one-robot rows
    params: Array  # (m, PARAMS)
    D_safe: Array  # (m,)
    D_safe_dot: Array  # (m,)
    sign: Array  # (m,) -1 restricted (eq. 4), +1 safe (eq. 5)


@jit
def split(buf, N, m, p):
    """Views of the workspace array ``buf`` of N joint velocities, m VFI rows, p robots:

    (H (N x N), f, W (m x N) row-normalised VFI rows, w, lb, ub, bu = [ub; w] and
    bl = [lb; -inf] (DAQP's stacked bounds: views, no copy), J (m x N) rows before
    normalisation, D, zeta, norms, feature (closest feature of SHAFT_SHAFT rows, index
    into distances.FEATURES), t_tilde (p x 3), r_tilde (p x 4), pred, bound, q_next).
    """
    o = 0
    H = buf[o:o + N * N].reshape(N, N)
    o += N * N
    f = buf[o:o + N]
    o += N
    lb = buf[o:o + N]
    bl = buf[o:o + N + m]
    o += N + m  # lb, then m entries of -inf
    ub = buf[o:o + N]
    bu = buf[o:o + N + m]
    w = buf[o + N:o + N + m]
    o += N + m
    W = buf[o:o + m * N].reshape(m, N)
    o += m * N
    J = buf[o:o + m * N].reshape(m, N)
    o += m * N
    D = buf[o:o + m]
    zeta = buf[o + m:o + 2 * m]
    norms = buf[o + 2 * m:o + 3 * m]
    feature = buf[o + 3 * m:o + 4 * m]
    pred = buf[o + 4 * m:o + 5 * m]
    bound = buf[o + 5 * m:o + 6 * m]
    o += 6 * m
    t_tilde = buf[o:o + 3 * p].reshape(p, 3)
    o += 3 * p
    r_tilde = buf[o:o + 4 * p].reshape(p, 4)
    o += 4 * p
    q_next = buf[o:o + N]
    return H, f, W, w, lb, ub, bu, bl, J, D, zeta, norms, feature, t_tilde, r_tilde, pred, bound, q_next


def workspace_size(N: int, m: int, p: int) -> int:
    return N * N + 3 * N + 2 * m + 2 * m * N + 6 * m + 7 * p + N


class Workspace:
    """The buffers of one step (N joint velocities, m VFI rows, p robots) in one array
    ``buf``, reused every step; the attributes are views of it (see ``split``).

    The kernels take ``buf`` and write into it: a compiled function pays about a
    microsecond per array it returns to Python, and several per named tuple it is
    given. pred, bound and q_next carry the discretization feedback to the next step.
    """

    def __init__(self, N: int, m: int, p: int):
        self.buf = np.zeros(workspace_size(N, m, p))
        (self.H, self.f, self.W, self.w, self.lb, self.ub, self.bu, self.bl, self.J, self.D, self.zeta,
         self.norms, self.feature, self.t_tilde, self.r_tilde, self.pred, self.bound, self.q_next) = split(
            self.buf, N, m, p)
        self.m = m


@jit
def _fill(a, v):
    for i in range(a.shape[0]):
        a[i] = v


@jit
def _fill2(a, v):
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            a[i, j] = v


@jit
def _segment(V, J, which):
    """(a, J_a, b, J_b, l, m, J_l, J_m) of a robot's shaft (which = 0: the block's a -> b)
    or wrist (1: the shaft end b -> the tip t, its line by ``line_from_points``)."""
    if which == 0.0:
        return V[7:10], J[10:13], V[10:13], J[13:16], V[13:16], V[16:19], J[16:19], J[19:22]
    l, m, Jl, Jm = line_from_points(V[10:13], J[13:16], V[0:3], J[0:3])
    return V[10:13], J[13:16], V[0:3], J[0:3], l, m, Jl, Jm


@jit
def _row_into(J, c0, g, Jp):
    """J[c0:c0+n] += g^T Jp for a 3-vector g and a 3 x n Jacobian Jp."""
    for j in range(Jp.shape[1]):
        J[c0 + j] += g[0] * Jp[0, j] + g[1] * Jp[1, j] + g[2] * Jp[2, j]


@jit
def assemble(buf, blocks, block_off, dofs, col_off, targets, Lambda, weights, alpha, eta, reg,
             q, q_min, q_max, qd_max, limit_gain,
             kind, robot_a, robot_b, params, D_safe, D_safe_dot, sign, predict, q_step, eta_d, dt, inf):
    """Write Problem (6) into the workspace array ``buf``; return whether all of it is finite.

    blocks: the robots' kinematics blocks concatenated (robot i at block_off[i]);
    targets (7 p,): t_d, r_d of each robot; Lambda (N,): damping diagonals; weights (p,): beta_i;
    limit_gain (p,): the damper gain k of robot i's joint limits, or a negative
    value for a robot without limits (then its q_dot is unbounded, +-inf).
    predict: use the rows' predictions in ws (same rows as the last step); they are
    used only if the robots executed the last step, ||q - q_next|| <= 0.1 q_step
    (q_step = dt ||q_dot|| of that step; see ``qp``).
    """
    p = dofs.shape[0]
    N = col_off[p]
    m = kind.shape[0]
    H, f, W, w, lb, ub, _, bl, J, D, zeta, norms, feature, t_tilde, r_tilde, pred, bound, q_next = split(buf, N, m, p)
    _fill2(H, 0.0)
    _fill(f, 0.0)
    for i in range(p):
        n, o, c0 = dofs[i], block_off[i], col_off[i]
        V = blocks[o:o + VALUES]
        Jk = blocks[o + VALUES:o + VALUES + ROWS * n].reshape(ROWS, n)
        tt, rt = robot_objective_into(H, f, c0, Jk[0:3], V[0:3], targets[7 * i:7 * i + 3], Jk[6:10], V[3:7],
                                      targets[7 * i + 3:7 * i + 7], Lambda[c0:c0 + n], alpha, eta, weights[i], reg)
        for k in range(3):
            t_tilde[i, k] = tt[k]
        for k in range(4):
            r_tilde[i, k] = rt[k]
        if limit_gain[i] < 0.0:
            for j in range(c0, c0 + n):
                lb[j] = -inf
                ub[j] = inf
        else:
            joint_bounds_into(lb, ub, c0, q[c0:c0 + n], q_min[c0:c0 + n], q_max[c0:c0 + n],
                              qd_max[c0:c0 + n], limit_gain[i])
    _fill2(J, 0.0)
    _fill(zeta, 0.0)
    _fill(feature, 0.0)
    for r in range(m):
        a, b, k = robot_a[r], robot_b[r], kind[r]
        na, oa, ca = dofs[a], block_off[a], col_off[a]
        Va = blocks[oa:oa + VALUES]
        Ja = blocks[oa + VALUES:oa + VALUES + ROWS * na].reshape(ROWS, na)
        P = params[r]
        if k == PLANE:
            Dr, zr, Jr = point_plane_rows(Va[0:3], Ja[0:3], params[r:r + 1, 0:3], params[r:r + 1, 3],
                                          params[r:r + 1, 4:7], params[r:r + 1, 7])
            D[r], zeta[r] = Dr[0], zr[0]
            for j in range(na):
                J[r, ca + j] = Jr[0, j]
        elif k == POINT:
            Dr, g_t, g_p = point_point_gradient(Va[0:3], P[0:3])
            D[r] = Dr
            zeta[r] = g_p @ P[3:6]
            _row_into(J[r], ca, g_t, Ja[0:3])
        elif k == LINE_POINT:
            Dr, g_p, g_l, g_m = point_line_gradient(P[0:3], Va[13:16], Va[16:19])
            D[r] = Dr
            zeta[r] = g_p @ P[3:6]
            _row_into(J[r], ca, g_l, Ja[16:19])
            _row_into(J[r], ca, g_m, Ja[19:22])
        else:
            nb, ob, cb = dofs[b], block_off[b], col_off[b]
            Vb = blocks[ob:ob + VALUES]
            Jb = blocks[ob + VALUES:ob + VALUES + ROWS * nb].reshape(ROWS, nb)
            if k == TIP_TIP:
                Dr, g1, g2 = point_point_gradient(Va[0:3], Vb[0:3])
                D[r] = Dr
                _row_into(J[r], ca, g1, Ja[0:3])
                _row_into(J[r], cb, g2, Jb[0:3])
            else:  # SHAFT_SHAFT: P[0], P[1] = 0 shaft a -> b, 1 wrist b -> tip, of robots a, b
                a1, Ja1, b1, Jb1, l1, m1, Jl1, Jm1 = _segment(Va, Ja, P[0])
                a2, Ja2, b2, Jb2, l2, m2, Jl2, Jm2 = _segment(Vb, Jb, P[1])
                Dr, J1, J2, fk = segment_pair_kernel(a1, Ja1, b1, Jb1, l1, m1, Jl1, Jm1,
                                                     a2, Ja2, b2, Jb2, l2, m2, Jl2, Jm2, SEGMENT_END_TOLERANCE)
                D[r] = Dr
                feature[r] = fk
                for j in range(na):
                    J[r, ca + j] += J1[j]
                for j in range(nb):
                    J[r, cb + j] += J2[j]
    if predict:
        e2 = 0.0
        for j in range(N):
            e2 += (q[j] - q_next[j]) ** 2
        predict = np.sqrt(e2) <= 0.1 * q_step + 1e-12
    if not predict:
        _fill(pred, np.nan)
    vfi_inequalities_into(W, w, norms, J, D, zeta, D_safe, D_safe_dot, sign, pred, bound, eta_d, dt)
    for j in range(N, N + m):
        bl[j] = -inf
    return all_finite(H, f, W, w, q)


@jit
def finish(out, buf, m, p, q, x, dt, remember):
    """After the solve: out = [x, q + dt x, t_tilde, r_tilde] (x = 0 for a failed solve);
    if remember, each row's prediction for the next step and q_next into the workspace.
    Returns the step's size dt ||x|| (or -1 when not remembering)."""
    N = q.shape[0]
    _, _, _, _, _, _, _, _, J, D, zeta, norms, _, t_tilde, r_tilde, pred, bound, q_next = split(buf, N, m, p)
    s = 0.0
    for j in range(N):
        out[j] = x[j]
        out[N + j] = q[j] + dt * x[j]
        s += x[j] * x[j]
    for i in range(p):
        for k in range(3):
            out[2 * N + 3 * i + k] = t_tilde[i, k]
        for k in range(4):
            out[2 * N + 3 * p + 4 * i + k] = r_tilde[i, k]
    if not remember:
        return -1.0
    predictions_into(pred, bound, J, D, zeta, x, norms, dt)
    for j in range(N):
        q_next[j] = out[N + j]
    return dt * np.sqrt(s)


@jit
def assemble_into(out, buf, blocks, block_off, dofs, col_off, targets, Lambda, weights, alpha, eta, reg,
                  q, q_min, q_max, qd_max, limit_gain,
                  kind, robot_a, robot_b, params, D_safe, D_safe_dot, sign, predict, q_step, eta_d, dt, inf):
    """``assemble`` for an outside solver: 0, or -1 for non-finite problem data (then out
    holds x = 0, q and the errors)."""
    finite = assemble(buf, blocks, block_off, dofs, col_off, targets, Lambda, weights, alpha, eta, reg,
                      q, q_min, q_max, qd_max, limit_gain,
                      kind, robot_a, robot_b, params, D_safe, D_safe_dot, sign, predict, q_step, eta_d, dt, inf)
    if finite:
        return 0
    finish(out, buf, kind.shape[0], dofs.shape[0], q, np.zeros(q.shape[0]), dt, False)
    return -1


@jit
def assemble_and_solve(out, buf, blocks, block_off, dofs, col_off, targets, Lambda, weights, alpha, eta, reg,
                       q, q_min, q_max, qd_max, limit_gain,
                       kind, robot_a, robot_b, params, D_safe, D_safe_dot, sign, predict, q_step, eta_d, dt, inf,
                       remember):
    """``assemble``, ``gi.solve_qp`` and ``finish`` in one call.

    Returns (status, iterations, q_step): status -1 for non-finite problem data, else a
    ``gi`` status (0 solved); on any failure x = 0 (the robots hold still).
    """
    N, m, p = q.shape[0], kind.shape[0], dofs.shape[0]
    x = np.zeros(N)
    if assemble_into(out, buf, blocks, block_off, dofs, col_off, targets, Lambda, weights, alpha, eta, reg,
                     q, q_min, q_max, qd_max, limit_gain,
                     kind, robot_a, robot_b, params, D_safe, D_safe_dot, sign, predict, q_step, eta_d, dt, inf) < 0:
        return -1, 0, -1.0
    H, f, W, w, lb, ub = split(buf, N, m, p)[:6]
    status, iterations = solve_qp(H, f, W, w, lb, ub, x)
    if status != 0:
        _fill(x, 0.0)
    return status, iterations, finish(out, buf, m, p, q, x, dt, remember)
