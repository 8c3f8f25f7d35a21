"""The test oracle: Problem (6) assembled from the constraint objects' readable math.

Independent of the compiled step (``controller.compiled``, ``rows``, ``assembly``):
the objective is written here with numpy from the formulas of ``controller.tasks``
(N_r = H-4(r_d) C4 J_r), the joint bounds from ``JointLimits``' docstring, every VFI
row from the readable rows of ``reference_rows`` (the Distance / PairDistance of ``controller.distances``),
the rows (4), (5) and the discretization feedback from ``controller.qp``'s docstring,
and the problem is solved by DAQP's Python binding.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import daqp
import numpy as np

from controller.dq import C4, conj, haminus4, qmul
from controller.qp import HESSIAN_REGULARIZATION

from .reference_distances import PairDistance
from .reference_rows import measure as reference_measure

INF = 1e30


class ReferenceStep(NamedTuple):
    ok: bool
    q_dot: np.ndarray  # all robots, stacked
    q_next: np.ndarray
    t_tilde: np.ndarray  # (p, 3)
    r_tilde: np.ndarray  # (p, 4)
    problem: tuple  # H, f, W, w, lb, ub
    D: dict  # constraint id -> D of each row
    labels: dict  # constraint id -> label of each row


def switching_error(r, r_d):
    """r* r_d - 1 if Re(r* r_d) > 0, else r* r_d + 1."""
    e = qmul(conj(r), r_d)
    e[0] += -1.0 if e[0] > 0.0 else 1.0
    return e


class ReferenceQP:
    """Problem (6) for the same arguments as TeleopQP (solved with DAQP)."""

    def __init__(self, dofs, Lambda, limits, constraints, params, discretization="predictive"):
        self.dofs, self.Lambda, self.limits = list(dofs), [np.asarray(L, float) for L in Lambda], limits
        self.constraints, self.params, self.discretization = constraints, params, discretization
        self.off = np.concatenate([[0], np.cumsum(self.dofs)]).astype(int)
        self.N = int(self.off[-1])
        self.reset()

    def reset(self):
        self.layout, self.pred, self.bound, self.q_next, self.q_step = None, None, None, None, -1.0
        self.err = None  # each row's last prediction error (None: none)

    def objective(self, kins, targets):
        P, p = self.params, len(self.dofs)
        weights = P.robot_weights(p)
        H, f = np.zeros((self.N, self.N)), np.zeros(self.N)
        t_tilde, r_tilde = np.zeros((p, 3)), np.zeros((p, 4))
        for i, (k, tgt) in enumerate(zip(kins, targets)):
            s = slice(self.off[i], self.off[i + 1])
            t_tilde[i] = k.tip.t - np.asarray(tgt.t_d, float)
            r_tilde[i] = switching_error(k.rotation.r, np.asarray(tgt.r_d, float))
            N_r = haminus4(np.asarray(tgt.r_d, float)) @ C4 @ k.rotation.J_r
            J_t, w = k.tip.J_t, weights[i]
            H[s, s] = 2 * w * (P.alpha * J_t.T @ J_t + (1 - P.alpha) * N_r.T @ N_r + np.diag(self.Lambda[i] ** 2))
            H[s, s] += HESSIAN_REGULARIZATION * np.eye(self.dofs[i])
            f[s] = 2 * w * P.eta * (P.alpha * J_t.T @ t_tilde[i] + (1 - P.alpha) * N_r.T @ r_tilde[i])
        return H, f, t_tilde, r_tilde

    def bounds(self, q):
        lb, ub = np.full(self.N, -INF), np.full(self.N, INF)
        for i, lim in enumerate(self.limits):
            if lim is None:
                continue
            s = slice(self.off[i], self.off[i + 1])
            k = min(lim.k, 1.0 / self.params.dt)
            lo = np.maximum(k * (lim.q_min - q[s]), -lim.qd_max)
            hi = np.minimum(k * (lim.q_max - q[s]), lim.qd_max)
            lb[s] = np.minimum(lo, np.maximum(hi, 0.0))  # outside a limit: only back toward it
            ub[s] = np.maximum(hi, np.minimum(lb[s], 0.0))
        return lb, ub

    def measure(self, kins):
        """Per enabled constraint: rows (D, J over all N columns, zeta, D_safe, D_safe_dot, sign, label)."""
        rows, layout = [], []
        for c in self.constraints:
            if not c.enabled:
                continue
            measured = reference_measure(c, kins)
            layout.append((c.id, len(measured)))
            D_safe, D_safe_dot = c.D_safe()
            for m, label in measured:
                J = np.zeros(self.N)
                a = c.robots[0]
                if isinstance(m, PairDistance):
                    b = c.robots[1]
                    J[self.off[a]:self.off[a + 1]] += m.J1
                    J[self.off[b]:self.off[b + 1]] += m.J2
                    zeta = 0.0
                else:
                    J[self.off[a]:self.off[a + 1]] = m.J
                    zeta = m.zeta
                rows.append((c.id, m.D, J, zeta, D_safe, D_safe_dot, c.sign, label))
        return rows, tuple(layout)

    def executed(self, q):
        return (self.q_step >= 0.0
                and math.sqrt(float((q - self.q_next) @ (q - self.q_next))) <= 0.1 * self.q_step + 1e-12)

    def step(self, q, kins, targets) -> ReferenceStep:
        P = self.params
        dt, q = P.dt, np.concatenate(q).astype(float)
        H, f, t_tilde, r_tilde = self.objective(kins, targets)
        lb, ub = self.bounds(q)
        rows, layout = self.measure(kins)
        predictive = self.discretization == "predictive" and layout == self.layout and self.executed(q)
        m = len(rows)
        W, w, norms = np.zeros((m, self.N)), np.zeros(m), np.zeros(m)
        last = self.err if predictive and self.err is not None else [None] * m
        self.err = [None] * m
        for r, (_, D, J, zeta, D_safe, D_safe_dot, sign, _) in enumerate(rows):
            eps = D - self.pred[r] if predictive else None
            if eps is not None and not abs(eps) <= self.bound[r]:
                eps = None
            e = 0.0 if eps is None else eps if last[r] is None else eps + sign * abs(eps - last[r])
            self.err[r] = eps
            norms[r] = np.linalg.norm(J)
            scale = 1.0 / norms[r] if norms[r] > 1e-12 else 1.0
            W[r] = sign * J * scale  # eq. (4) for sign -1, eq. (5) for sign +1
            w[r] = -sign * (P.eta_d * (D - D_safe) + zeta - D_safe_dot + e / dt) * scale
        D_of, labels_of = {}, {}
        for cid, D, *_, label in rows:
            D_of.setdefault(cid, []).append(D)
            labels_of.setdefault(cid, []).append(label)
        problem = (H, f, W, w, lb, ub)
        if not all(np.all(np.isfinite(a)) for a in (H, f, W, w, q)):
            self.reset()
            zero = np.zeros(self.N)
            return ReferenceStep(False, zero, q, t_tilde, r_tilde, problem, D_of, labels_of)
        x, _, flag, _ = daqp.solve(H, f, W, np.concatenate([ub, w]), np.concatenate([lb, np.full(m, -INF)]),
                                   np.zeros(self.N + m, dtype=np.int32), primal_tol=1e-10)
        ok = flag >= 1
        x = np.array(x) if ok else np.zeros(self.N)
        self.layout = layout
        if self.discretization == "predictive":
            speed = np.linalg.norm(x)
            self.pred = [D + dt * (J @ x + zeta) for _, D, J, zeta, *_ in rows]
            self.bound = [dt * (norms[r] * speed + abs(row[3])) + 1e-15 for r, row in enumerate(rows)]
            self.q_next, self.q_step = q + dt * x, dt * speed
        return ReferenceStep(ok, x, q + dt * x, t_tilde, r_tilde, problem, D_of, labels_of)
