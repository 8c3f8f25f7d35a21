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

from typing import NamedTuple

import numpy as np

from .dq import C4, Array, haminus4, qmul


class Objective(NamedTuple):
    """Quadratic objective (1/2) q_dot^T H q_dot + f^T q_dot."""

    H: Array
    f: Array


def conj4(r: Array) -> Array:
    return r * np.array([1.0, -1.0, -1.0, -1.0])


def switching_rotation_error(r: Array, r_d: Array) -> Array:
    """r_tilde = r* r_d - 1 if that is closer to 0 than r* r_d + 1, else r* r_d + 1.

    Both r and -r are the same orientation; the switch removes unwinding:
    r_d = -r gives r_tilde = 0. ||r* r_d - 1|| < ||r* r_d + 1|| iff Re(r* r_d) > 0.
    """
    e = qmul(conj4(r), r_d)
    e[0] += -1.0 if e[0] > 0.0 else 1.0
    return e


def rotation_error_jacobian(r_d: Array, J_r: Array) -> Array:
    """N_r = H-4(r_d) C4 J_r, the Jacobian of r* r_d (and of r_tilde) for constant r_d."""
    return haminus4(r_d) @ C4 @ J_r


def pose_objective(
    J_t: Array,
    t_tilde: Array,
    N_r: Array,
    r_tilde: Array,
    Lambda: Array,
    alpha: float,
    eta: float,
    weight: float,
) -> Objective:
    """weight * F_i as (H, f) for one robot's q_dot.

    Expanding the squares (constant terms dropped, factor 2 kept so H is the
    Hessian): H = 2 w [alpha J_t^T J_t + (1 - alpha) N_r^T N_r + Lambda^T Lambda],
    f = 2 w eta [alpha J_t^T t_tilde + (1 - alpha) N_r^T r_tilde].
    ``Lambda`` is the diagonal of the damping matrix (one entry per joint).
    """
    a = 2.0 * weight * alpha
    b = 2.0 * weight * (1.0 - alpha)
    J = np.concatenate((J_t, N_r))
    c = np.array([a, a, a, b, b, b, b])
    Jc = J.T * c
    H = Jc @ J
    H.flat[:: H.shape[0] + 1] += 2.0 * weight * Lambda * Lambda
    f = Jc @ (eta * np.concatenate((t_tilde, r_tilde)))
    return Objective(H, f)
