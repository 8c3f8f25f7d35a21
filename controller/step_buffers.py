"""The buffers of one compiled step, as named segments of one float array.

A step over N joint velocities, m VFI rows and p robots writes its problem and its
bookkeeping into one reused array ``buf``. Its head is a table of segment starts: the
segment k (one of the names below) is ``buf[int(buf[k]):int(buf[k + 1])]`` (``segment``),
so a kernel takes one array and finds every buffer by name:

    H (N x N), F (N)             the objective  (1/2) q_dot^T H q_dot + f^T q_dot
    BL = [lb; -inf (m)]          lower bounds, then the rows' (absent) lower bounds
    BU = [ub; w]                 upper bounds, then the VFI rows' right-hand sides
    W (m x N)                    the VFI rows, each normalised to unit norm: W q_dot <= w
    J (m x N)                    the rows' distance Jacobians before normalisation
    D, ZETA, NORMS               each row's distance D, residual zeta (eq. 3) and ||J||
    FEATURE                      each segment row's closest feature (a ``distances.FEATURES`` code)
    PRED, BOUND                  each row's one-step prediction and its bound (``qp``)
    ERR                          each row's discretization error as last measured (NaN: none)
    T_TILDE (3 p), R_TILDE (4 p) the robots' tracking errors
    Q_NEXT (N), STEP (1)         the q the last step commanded and its size dt ||q_dot||
                                 (-1: no step to compare with)
    X (N), LAM (N + m)           the solution and the solver's multipliers

BL and BU are DAQP's stacked bounds (simple bounds first) as they are, no copy.
PRED, BOUND, ERR, Q_NEXT and STEP carry the discretization feedback to the next step.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .dq import Array

(H, F, BL, BU, W, J, D, ZETA, NORMS, FEATURE, PRED, BOUND, ERR, T_TILDE, R_TILDE, Q_NEXT, STEP, X,
 LAM) = range(19)
SEGMENTS = 19
NAMES = ("H", "F", "BL", "BU", "W", "J", "D", "ZETA", "NORMS", "FEATURE", "PRED", "BOUND", "ERR", "T_TILDE",
         "R_TILDE", "Q_NEXT", "STEP", "X", "LAM")


def sizes(N: int, m: int, p: int) -> tuple[int, ...]:
    """Length of each segment, in the order of the names."""
    return (N * N, N, N + m, N + m, m * N, m * N, m, m, m, m, m, m, m, 3 * p, 4 * p, N, 1, N, N + m)


@jit
def segment(buf, k):
    """Segment k of the step buffer ``buf`` (a view)."""
    return buf[int(buf[k]):int(buf[k + 1])]


@jit
def fill(a, v):
    """Set every entry of the 1-D array a to v."""
    for i in range(a.shape[0]):
        a[i] = v


class StepBuffers:
    """The step buffer of one QP (``buf``) with its segments as named views.

    ``m`` is the number of VFI rows it was made for; a QP makes a new one when m changes.
    """

    def __init__(self, N: int, m: int, p: int):
        head = SEGMENTS + 1
        starts = np.concatenate([[0], np.cumsum(sizes(N, m, p))]) + head
        self.buf = np.zeros(int(starts[-1]))
        self.buf[:head] = starts
        self.N, self.m, self.p = N, m, p
        v = {name: self.buf[int(starts[k]):int(starts[k + 1])] for k, name in enumerate(NAMES)}
        self.H = v["H"].reshape(N, N)
        self.f, self.bl, self.bu = v["F"], v["BL"], v["BU"]
        self.lb, self.ub, self.w = self.bl[:N], self.bu[:N], self.bu[N:]
        self.W, self.J = v["W"].reshape(m, N), v["J"].reshape(m, N)
        self.D, self.zeta, self.norms, self.feature = v["D"], v["ZETA"], v["NORMS"], v["FEATURE"]
        self.pred, self.bound, self.q_next, self.step = v["PRED"], v["BOUND"], v["Q_NEXT"], v["STEP"]
        self.err = v["ERR"]
        self.err[:] = np.nan
        self.t_tilde, self.r_tilde = v["T_TILDE"].reshape(p, 3), v["R_TILDE"].reshape(p, 4)
        self.x, self.lam = v["X"], v["LAM"]
        self.step[0] = -1.0

    def problem(self) -> tuple[Array, Array, Array, Array, Array, Array]:
        """Copies of (H, f, W, w, lb, ub) as the last step handed them to the solver."""
        return tuple(np.array(a) for a in (self.H, self.f, self.W, self.w, self.lb, self.ub))
