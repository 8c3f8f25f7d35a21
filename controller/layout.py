"""The flat kinematics block of one robot: what the compiled assembly reads.

One float array per robot and step holds every value and Jacobian row the QP
needs, so the whole Problem (6) can be assembled by one compiled call:

    block = [ values (VALUES) | Jacobian rows (ROWS x n, row-major) ]

values: t (0:3) tip position, m; r (3:7) tip rotation wxyz; a (7:10), b (10:13)
shaft ends (b on the tool-tip side), m; l (13:16) shaft direction a -> b;
m (16:19) its moment a x l, m; vec(R) (19:28) tip rotation matrix, row-major.

Jacobian rows (each n wide): J_t (0:3), J_w (3:6) angular velocity, J_r (6:10)
quaternion rate, J_ta (10:13), J_tb (13:16) shaft ends, J_l (16:19), J_m (19:22).

``robots`` fills it in its compiled kinematics kernel; ``pack`` builds it from
any object with ``tip``, ``rotation`` and ``shaft`` attributes (tests, custom
robots), so the compiled assembly accepts every kinematics the reference one does.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .dq import Array

VALUES = 28
ROWS = 22

# value offsets
T, R, A, B, L, M, RMAT = 0, 3, 7, 10, 13, 16, 19
# Jacobian row offsets
J_T, J_W, J_R, J_A, J_B, J_L, J_M = 0, 3, 6, 10, 13, 16, 19


def block_size(n: int) -> int:
    """Length of the block of an n-joint robot."""
    return VALUES + ROWS * n


def pack(k: Any) -> Array:
    """The block of a kinematics object (``tip``, ``rotation``, ``shaft``; ``J6_tip`` and
    ``tip_R`` are optional and zero when missing: the assembly does not read them)."""
    block = getattr(k, "block", None)
    if block is not None:
        return block
    n = k.tip.J_t.shape[1]
    out = np.zeros(block_size(n))
    V, J = out[:VALUES], out[VALUES:].reshape(ROWS, n)
    s = k.shaft
    V[T:T + 3], V[R:R + 4] = k.tip.t, k.rotation.r
    V[A:A + 3], V[B:B + 3] = s.a.t, s.b.t
    V[L:L + 3], V[M:M + 3] = s.line.l, s.line.m
    tip_R = getattr(k, "tip_R", None)
    if tip_R is not None:
        V[RMAT:RMAT + 9] = np.asarray(tip_R).reshape(9)
    J[J_T:J_T + 3] = k.tip.J_t
    J6 = getattr(k, "J6_tip", None)
    if J6 is not None:
        J[J_W:J_W + 3] = np.asarray(J6)[3:6]
    J[J_R:J_R + 4] = k.rotation.J_r
    J[J_A:J_A + 3], J[J_B:J_B + 3] = s.a.J_t, s.b.J_t
    J[J_L:J_L + 3], J[J_M:J_M + 3] = s.line.J_l, s.line.J_m
    return out
