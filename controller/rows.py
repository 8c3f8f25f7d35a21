"""Compiled measurement of the VFI rows: D, its Jacobian J and residual zeta per row (eq. 3).

One row of the program (``layout``: its kind, robots and params) and the robots'
kinematics blocks give the row's distance D (m or m^2), J (the row of the
centralized Jacobian: each coupled robot's columns) and zeta, with
D_dot = J q_dot + zeta. The formulas are those of ``distances`` (point, line and
segment distances, squared) and of the signed point-plane distance
d = <t, n> - d_pi, J = n^T J_t, zeta = <t, n_dot> - d_pi_dot.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .distances import dot, line_from_points, point_line_gradient, point_point_gradient, segment_pair_kernel
from .layout import (
    J_A,
    J_B,
    J_L,
    J_M,
    J_T,
    KIND_A,
    KIND_B,
    KIND_GEOMETRY,
    LINE_POINT,
    PARAMS,
    PLANE,
    POINT,
    ROBOT_BLOCK,
    ROBOT_COL,
    ROBOT_N,
    ROW_PARAMS,
    ROWS,
    SEGMENT_END_TOLERANCE,
    SHAFT,
    SHAFT_A,
    SHAFT_B,
    SHAFT_L,
    SHAFT_M,
    SHAFT_SHAFT,
    TIP_T,
    TIP_TIP,
    VALUES,
)


@jit
def robot_block(blocks, robots, i):
    """(values, Jacobian rows ROWS x n) of robot i's block in the concatenated blocks."""
    n, o = robots[i, ROBOT_N], robots[i, ROBOT_BLOCK]
    return blocks[o:o + VALUES], blocks[o + VALUES:o + VALUES + ROWS * n].reshape(ROWS, n)


@jit
def add_chained(Jrow, c0, g, Jp):
    """Jrow[c0:c0+n] += g^T Jp for a 3-vector g and a 3 x n Jacobian Jp (the chain rule)."""
    for j in range(Jp.shape[1]):
        Jrow[c0 + j] += g[0] * Jp[0, j] + g[1] * Jp[1, j] + g[2] * Jp[2, j]


@jit
def segment_of(V, Jk, which):
    """(a, J_a, b, J_b, l, m, J_l, J_m) of a robot's shaft (which = SHAFT: a -> b) or wrist
    (WRIST: the shaft end b -> the tip t, its line by ``line_from_points``)."""
    if which == SHAFT:
        return (V[SHAFT_A:SHAFT_A + 3], Jk[J_A:J_A + 3], V[SHAFT_B:SHAFT_B + 3], Jk[J_B:J_B + 3],
                V[SHAFT_L:SHAFT_L + 3], V[SHAFT_M:SHAFT_M + 3], Jk[J_L:J_L + 3], Jk[J_M:J_M + 3])
    l, m, Jl, Jm = line_from_points(V[SHAFT_B:SHAFT_B + 3], Jk[J_B:J_B + 3], V[TIP_T:TIP_T + 3], Jk[J_T:J_T + 3])
    return V[SHAFT_B:SHAFT_B + 3], Jk[J_B:J_B + 3], V[TIP_T:TIP_T + 3], Jk[J_T:J_T + 3], l, m, Jl, Jm


@jit
def plane_row(Jrow, c0, V, Jk, P):
    """Signed d = <t, n> - d_pi of the tip against the plane P = (n, d_pi, n_dot, d_pi_dot);
    writes J = n^T J_t; returns (d, zeta = <t, n_dot> - d_pi_dot)."""
    t = V[TIP_T:TIP_T + 3]
    add_chained(Jrow, c0, P[0:3], Jk[J_T:J_T + 3])
    d = P[0] * t[0] + P[1] * t[1] + P[2] * t[2] - P[3]
    zeta = P[4] * t[0] + P[5] * t[1] + P[6] * t[2] - P[7]
    return d, zeta


@jit
def measure_row(Jrow, blocks, robots, kind, P):
    """Write row r's Jacobian into Jrow (zeroed, N wide); return (D, zeta, feature).

    kind: the row's entry of the row-kinds table; P: its PARAMS params. feature is the closest
    feature of a segment pair (index into ``distances.FEATURES``), 0 for other kinds.
    """
    k, a, b = kind[KIND_GEOMETRY], kind[KIND_A], kind[KIND_B]
    Va, Ja = robot_block(blocks, robots, a)
    ca = robots[a, ROBOT_COL]
    if k == PLANE:
        D, zeta = plane_row(Jrow, ca, Va, Ja, P)
        return D, zeta, 0
    if k == POINT:  # D = ||t - p||^2, zeta = <dD/dp, p_dot>
        D, g_t, g_p = point_point_gradient(Va[TIP_T:TIP_T + 3], P[0:3])
        add_chained(Jrow, ca, g_t, Ja[J_T:J_T + 3])
        return D, dot(g_p, P[3:6]), 0
    if k == LINE_POINT:  # D = ||p x l - m||^2 of the shaft line l + eps m
        D, g_p, g_l, g_m = point_line_gradient(P[0:3], Va[SHAFT_L:SHAFT_L + 3], Va[SHAFT_M:SHAFT_M + 3])
        add_chained(Jrow, ca, g_l, Ja[J_L:J_L + 3])
        add_chained(Jrow, ca, g_m, Ja[J_M:J_M + 3])
        return D, dot(g_p, P[3:6]), 0
    Vb, Jb = robot_block(blocks, robots, b)
    cb = robots[b, ROBOT_COL]
    if k == TIP_TIP:  # D = ||t_a - t_b||^2
        D, g1, g2 = point_point_gradient(Va[TIP_T:TIP_T + 3], Vb[TIP_T:TIP_T + 3])
        add_chained(Jrow, ca, g1, Ja[J_T:J_T + 3])
        add_chained(Jrow, cb, g2, Jb[J_T:J_T + 3])
        return D, 0.0, 0
    if k != SHAFT_SHAFT:  # no row of another kind: D NaN, a non-finite problem, the robots hold still
        return np.nan, np.nan, 0
    # SHAFT_SHAFT: P[0], P[1] say which segment of robots a and b
    a1, Ja1, b1, Jb1, l1, m1, Jl1, Jm1 = segment_of(Va, Ja, P[0])
    a2, Ja2, b2, Jb2, l2, m2, Jl2, Jm2 = segment_of(Vb, Jb, P[1])
    D, J1, J2, feature = segment_pair_kernel(a1, Ja1, b1, Jb1, l1, m1, Jl1, Jm1,
                                             a2, Ja2, b2, Jb2, l2, m2, Jl2, Jm2, SEGMENT_END_TOLERANCE)
    for j in range(J1.shape[0]):
        Jrow[ca + j] += J1[j]
    for j in range(J2.shape[0]):
        Jrow[cb + j] += J2[j]
    return D, 0.0, feature


@jit
def measure_rows(J, D, zeta, feature, blocks, robots, kinds, rows):
    """Every row of the program: J (m x N) zeroed and filled, D, zeta, feature (m,)."""
    for r in range(kinds.shape[0]):
        for j in range(J.shape[1]):
            J[r, j] = 0.0
        D[r], zeta[r], f = measure_row(J[r], blocks, robots, kinds[r], rows[r, ROW_PARAMS:ROW_PARAMS + PARAMS])
        feature[r] = f

