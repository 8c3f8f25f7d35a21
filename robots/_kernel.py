"""Compiled per-step kernel of ``Robot.kinematics``: tip and shaft primitives from
the pinocchio WORLD Jacobian and two frame placements.

Numba-compiled (``cache=True``: the first run on a machine compiles, later runs load
the machine code). ``VFI_TELEOP_NO_JIT=1`` (as for ``controller``) or a missing numba
runs the same function as plain Python: correct but slow.

Math (world frame; [v_O; w] = JW[:, j] q_dot_j the WORLD joint Jacobian, v_O the
velocity of the body point at the world origin, m/s, and w the angular velocity,
rad/s):

* point p on the body: p_dot = v_O + w x p  (= ``point_jacobian``);
* rotation r (wxyz): r_dot = (1/2) (0, w) r, i.e. J_r = (1/2) H-4(r)[:, 1:] J_w
  (= ``rotation_jacobian``);
* a frame on joint k moves with the columns of the joints supporting k; the
  others are zero;
* Pluecker line l + eps m on the body: l_dot = w x l, m_dot = v_O x l + w x m
  (the motion cross product of the twist with the line; = ``line_from_frame``).
"""

from __future__ import annotations

import math
import os

import numpy as np

try:  # pragma: no cover - exercised by whichever mode the suite runs in
    if os.environ.get("VFI_TELEOP_NO_JIT"):
        raise ImportError
    from numba import njit

    def _jit(fn):
        return njit(cache=True, nogil=True)(fn)

except ImportError:  # pragma: no cover

    def _jit(fn):
        return fn


ROWS = 22
"""Rows of the Jacobian block: J_t (0:3), J_w (3:6), J_r (6:10), J_ta (10:13),
J_tb (13:16), J_l (16:19), J_m (19:22)."""

VALUES = 28
"""Entries of the value vector: t (0:3), r (3:7), a (7:10), b (10:13), l (13:16),
m (16:19), vec(R) row-major (19:28)."""


@_jit
def tool_kinematics(JW, Ht, Ha, params):  # pragma: no cover - compiled
    """Values and Jacobians of the tool tip and shaft, in one array W.

    JW (6 x n): WORLD Jacobian of all joints (pinocchio ``data.J``); Ht, Ha (4 x 4):
    world poses of the tip frame and of the shaft end a; params: u (3,) the shaft
    direction a -> b in frame a, L the shaft length (m), then per velocity column j
    moves_tip[j] and moves_shaft[j] (1.0 if joint j carries the tip / shaft link,
    else 0.0). Returns W (28 + 22 n): the values laid out as ``VALUES``, then the
    22 x n Jacobian block laid out as ``ROWS`` (row-major).
    """
    n = JW.shape[1]
    W = np.empty(VALUES + ROWS * n)
    V = W[:VALUES]
    J = W[VALUES:].reshape(ROWS, n)
    u0, u1, u2, L = params[0], params[1], params[2], params[3]
    tx, ty, tz = Ht[0, 3], Ht[1, 3], Ht[2, 3]
    r00, r01, r02 = Ht[0, 0], Ht[0, 1], Ht[0, 2]
    r10, r11, r12 = Ht[1, 0], Ht[1, 1], Ht[1, 2]
    r20, r21, r22 = Ht[2, 0], Ht[2, 1], Ht[2, 2]
    # quaternion of the tip rotation, w >= 0 (Shepperd, as controller.dq.quaternion_from_matrix)
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        qw, qx, qy, qz = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        qw, qx, qy, qz = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        qw, qx, qy, qz = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        qw, qx, qy, qz = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    k = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if qw < 0.0:
        k = -k
    qw, qx, qy, qz = qw * k, qx * k, qy * k, qz * k
    # shaft: a, l = R_a u, b = a + L l, m = a x l
    ax, ay, az = Ha[0, 3], Ha[1, 3], Ha[2, 3]
    lx = Ha[0, 0] * u0 + Ha[0, 1] * u1 + Ha[0, 2] * u2
    ly = Ha[1, 0] * u0 + Ha[1, 1] * u1 + Ha[1, 2] * u2
    lz = Ha[2, 0] * u0 + Ha[2, 1] * u1 + Ha[2, 2] * u2
    bx, by, bz = ax + L * lx, ay + L * ly, az + L * lz
    mx, my, mz = ay * lz - az * ly, az * lx - ax * lz, ax * ly - ay * lx
    V[0], V[1], V[2] = tx, ty, tz
    V[3], V[4], V[5], V[6] = qw, qx, qy, qz
    V[7], V[8], V[9] = ax, ay, az
    V[10], V[11], V[12] = bx, by, bz
    V[13], V[14], V[15] = lx, ly, lz
    V[16], V[17], V[18] = mx, my, mz
    V[19], V[20], V[21] = r00, r01, r02
    V[22], V[23], V[24] = r10, r11, r12
    V[25], V[26], V[27] = r20, r21, r22
    for j in range(n):
        if params[4 + j] == 0.0:  # joint j does not move the tip (a branch of a tree)
            for i in range(ROWS):
                J[i, j] = 0.0
            continue
        vx, vy, vz = JW[0, j], JW[1, j], JW[2, j]
        wx, wy, wz = JW[3, j], JW[4, j], JW[5, j]
        # tip: v_O + w x t; w; r_dot = (1/2) (0, w) r
        J[0, j] = vx + wy * tz - wz * ty
        J[1, j] = vy + wz * tx - wx * tz
        J[2, j] = vz + wx * ty - wy * tx
        J[3, j], J[4, j], J[5, j] = wx, wy, wz
        J[6, j] = -0.5 * (wx * qx + wy * qy + wz * qz)
        J[7, j] = 0.5 * (qw * wx + wy * qz - wz * qy)
        J[8, j] = 0.5 * (qw * wy + wz * qx - wx * qz)
        J[9, j] = 0.5 * (qw * wz + wx * qy - wy * qx)
        if params[4 + n + j] == 0.0:
            for i in range(10, ROWS):
                J[i, j] = 0.0
            continue
        J[10, j] = vx + wy * az - wz * ay  # a_dot = v_O + w x a
        J[11, j] = vy + wz * ax - wx * az
        J[12, j] = vz + wx * ay - wy * ax
        J[13, j] = vx + wy * bz - wz * by  # b_dot = v_O + w x b
        J[14, j] = vy + wz * bx - wx * bz
        J[15, j] = vz + wx * by - wy * bx
        J[16, j] = wy * lz - wz * ly  # l_dot = w x l
        J[17, j] = wz * lx - wx * lz
        J[18, j] = wx * ly - wy * lx
        J[19, j] = vy * lz - vz * ly + wy * mz - wz * my  # m_dot = v_O x l + w x m
        J[20, j] = vz * lx - vx * lz + wz * mx - wx * mz
        J[21, j] = vx * ly - vy * lx + wx * my - wy * mx
    return W
