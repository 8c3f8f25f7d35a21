"""Compiled assembly of Problem (6): objective blocks, joint bounds, VFI rows.

Each kernel writes into buffers it is given (``step_buffers``). The math is the one
documented in ``tasks`` (objective), ``constraints`` (eqs. 4, 5 and the
joint-limit dampers) and ``qp`` (the discretization feedback).
"""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .distances import dot
from .dq import Array
from .tasks import pose_objective, rotation_error_jacobian, switching_rotation_error


@jit
def robot_objective_into(H, f, off, J_t, t, t_d, J_r, r, r_d, Lambda, alpha, eta, weight, reg):
    """Add robot i's task F_i, weighted, into H and f; return (t_tilde, r_tilde).

    weight * F_i's (H, f) goes into rows and columns off.. of H and f, plus ``reg`` on the
    diagonal (so H is positive definite even for weight 0).
    """
    t_tilde = np.empty(3)
    for k in range(3):
        t_tilde[k] = t[k] - t_d[k]
    r_tilde = switching_rotation_error(r, r_d)
    N_r = rotation_error_jacobian(r_d, J_r)
    Hi, fi = pose_objective(J_t, t_tilde, N_r, r_tilde, Lambda, alpha, eta, weight)
    n = Hi.shape[0]
    for i in range(n):
        for j in range(n):
            H[off + i, off + j] = Hi[i, j]
        H[off + i, off + i] += reg
        f[off + i] = fi[i]
    return t_tilde, r_tilde


@jit
def joint_bounds_into(lb, ub, off, q, q_min, q_max, qd_max, k):
    """Velocity-damper position limits intersected with velocity limits (see JointLimits)."""
    for j in range(q.shape[0]):
        lo = max(k * (q_min[j] - q[j]), -qd_max[j])
        hi = min(k * (q_max[j] - q[j]), qd_max[j])
        lo = min(lo, max(hi, 0.0))  # outside a limit: only back toward it
        hi = max(hi, min(lo, 0.0))
        lb[off + j] = lo
        ub[off + j] = hi


@jit
def vfi_inequalities_into(W, w, norms, J, D, zeta, D_safe, D_safe_dot, sign, pred, bound, err, eta_d, dt):
    """Rows sign J q_dot <= -sign [eta_d (D - D_safe) + zeta - D_safe_dot + e/dt], row-normalised.

    sign = -1: restricted zone, eq. (4); sign = +1: safe zone, eq. (5).
    e = feedback(eps, err) of each row's one-step prediction error eps = D - pred, used when
    |eps| <= bound (pred = NaN: no prediction, e = 0; see ``qp``); ``err`` holds each row's
    last eps (NaN: none) and is updated to this step's (NaN when it was not used).
    Writes W, w and norms: every row of W scaled to unit norm (the same
    feasible set, better conditioned); norms are the rows' norms before scaling.
    """
    m, N = J.shape
    for i in range(m):
        s2 = 0.0
        for j in range(N):
            s2 += J[i, j] * J[i, j]
        nrm = np.sqrt(s2)
        norms[i] = nrm
        scale = 1.0 / nrm if nrm > 1e-12 else 1.0
        for j in range(N):
            W[i, j] = sign[i] * J[i, j] * scale
        eps = D[i] - pred[i]
        if not abs(eps) <= bound[i]:  # also false for NaN
            eps = np.nan
        e = feedback(eps, err[i], sign[i])
        err[i] = eps
        w[i] = -sign[i] * (eta_d * (D[i] - D_safe[i]) + zeta[i] - D_safe_dot[i] + e / dt) * scale


@jit
def feedback(eps, last, sign):
    """The discretization feedback e of one row: eps + sign |eps - last| (0 without eps).

    eps is the error of the last step's prediction, last the one before (NaN: none, no margin).
    The margin |eps - last| moves e to the safe side (down for a restricted zone, sign -1; up
    for a safe zone, +1) by how much the error changed in one step (``qp``: the bound).
    """
    if eps != eps:  # NaN: no feedback
        return 0.0
    if last != last:
        return eps
    return eps + sign * abs(eps - last)


@jit
def predictions_into(pred, bound, J, D, zeta, q_dot, norms, dt):
    """Each row's prediction for the next step and the bound on its discretization error.

    The prediction is D + dt (J q_dot + zeta); the bound dt (||J|| ||q_dot|| + |zeta|) is how far a
    prediction error can be a discretization error.
    """
    speed = np.sqrt(dot(q_dot, q_dot))
    for i in range(J.shape[0]):
        s = 0.0
        for j in range(J.shape[1]):
            s += J[i, j] * q_dot[j]
        pred[i] = D[i] + dt * (s + zeta[i])
        bound[i] = dt * (norms[i] * speed + abs(zeta[i])) + 1e-15


@jit
def all_finite(H: Array, f: Array, W: Array, w: Array, q: Array) -> bool:
    """True when no entry of the QP data or of q is NaN or infinite."""
    return bool(
        np.isfinite(H).all() and np.isfinite(f).all() and np.isfinite(W).all()
        and np.isfinite(w).all() and np.isfinite(q).all()
    )
