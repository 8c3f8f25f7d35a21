"""The tracking terms of the teleoperation objective, Problem (6).

For robot i with weight beta_i (beta_1 = beta, beta_2 = 1 - beta in the paper):

    F_i = alpha f_t,i + (1 - alpha) f_r,i + f_Lambda,i
    f_t = ||J_t q_dot + eta vec3 t_tilde||^2,   t_tilde = t - t_d
    f_r = ||N_r q_dot + eta vec4 r_tilde||^2,   r_tilde: switching error (Sec. IV-A-4)
    f_Lambda = ||Lambda q_dot||^2

The paper writes f_r with J_r; the Jacobian consistent with its error r* r_d -+ 1
is N_r = H-4(r_d) C4 J_r (d/dt (r* r_d) = H-4(r_d) C4 vec4 r_dot for a constant
r_d), which makes N_r q_dot = -eta r_tilde give r_tilde_dot = -eta r_tilde.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .dq import Array


def conj4(r: Array) -> Array:
    """vec4 of the conjugate r*."""
    return r * np.array([1.0, -1.0, -1.0, -1.0])


@jit
def _qmul(a: Array, b: Array) -> Array:
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@jit
def switching_rotation_error(r: Array, r_d: Array) -> Array:
    """r_tilde = r* r_d - 1 if that is closer to 0 than r* r_d + 1, else r* r_d + 1.

    Both r and -r are the same orientation; the switch removes unwinding:
    r_d = -r gives r_tilde = 0. ||r* r_d - 1|| < ||r* r_d + 1|| iff Re(r* r_d) > 0.
    """
    rc = np.empty(4)
    rc[0] = r[0]
    rc[1:] = -r[1:]
    e = _qmul(rc, r_d)
    e[0] += -1.0 if e[0] > 0.0 else 1.0
    return e


@jit
def rotation_error_jacobian(r_d: Array, J_r: Array) -> Array:
    """N_r = H-4(r_d) C4 J_r, the Jacobian of r* r_d (and of r_tilde) for constant r_d."""
    w, x, y, z = r_d[0], r_d[1], r_d[2], r_d[3]
    # H-4(r_d) C4 = [[w, x, y, z], [x, -w, -z, y], [y, z, -w, -x], [z, -y, x, -w]]
    n = J_r.shape[1]
    N_r = np.empty((4, n))
    for j in range(n):
        a, b, c, d = J_r[0, j], J_r[1, j], J_r[2, j], J_r[3, j]
        N_r[0, j] = w * a + x * b + y * c + z * d
        N_r[1, j] = x * a - w * b - z * c + y * d
        N_r[2, j] = y * a + z * b - w * c - x * d
        N_r[3, j] = z * a - y * b + x * c - w * d
    return N_r


@jit
def pose_objective(
    J_t: Array,
    t_tilde: Array,
    N_r: Array,
    r_tilde: Array,
    Lambda: Array,
    alpha: float,
    eta: float,
    weight: float,
) -> tuple[Array, Array]:
    """weight * F_i as (H, f) for one robot's q_dot.

    Expanding the squares (constant terms dropped, factor 2 kept so H is the
    Hessian): H = 2 w [alpha J_t^T J_t + (1 - alpha) N_r^T N_r + Lambda^T Lambda],
    f = 2 w eta [alpha J_t^T t_tilde + (1 - alpha) N_r^T r_tilde].
    ``Lambda`` is the diagonal of the damping matrix (one entry per joint).
    Written as loops: at 3 x n and 4 x n a BLAS call costs more than the arithmetic.
    """
    a = 2.0 * weight * alpha
    b = 2.0 * weight * (1.0 - alpha)
    n = J_t.shape[1]
    H = np.empty((n, n))
    f = np.empty(n)
    for i in range(n):
        for j in range(i, n):
            st = J_t[0, i] * J_t[0, j] + J_t[1, i] * J_t[1, j] + J_t[2, i] * J_t[2, j]
            sr = (N_r[0, i] * N_r[0, j] + N_r[1, i] * N_r[1, j] + N_r[2, i] * N_r[2, j]
                  + N_r[3, i] * N_r[3, j])
            H[i, j] = H[j, i] = a * st + b * sr
        H[i, i] += 2.0 * weight * Lambda[i] * Lambda[i]
        ft = J_t[0, i] * t_tilde[0] + J_t[1, i] * t_tilde[1] + J_t[2, i] * t_tilde[2]
        fr = N_r[0, i] * r_tilde[0] + N_r[1, i] * r_tilde[1] + N_r[2, i] * r_tilde[2] + N_r[3, i] * r_tilde[3]
        f[i] = eta * (a * ft + b * fr)
    return H, f
