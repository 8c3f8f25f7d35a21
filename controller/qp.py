"""The centralized teleoperation QP, Problem (6), for p >= 1 robots.

    min_{q_dot}  sum_i beta_i F_i(q_dot_i)     subject to  W q_dot <= w,  lb <= q_dot <= ub

with F_i of ``tasks.pose_objective``, beta_1 = beta and beta_2 = 1 - beta for
two robots (any weights summing to 1 for p robots), W q_dot <= w the VFI rows
(eqs. 4, 5) and the joint limits as bounds. q_dot stacks the robots' joint
velocities (eq. 1); a constraint coupling two robots fills both robots' columns.

Discretization. The VFI rows bound the continuous derivative D_dot, but the
robot moves in steps q+ = q + dt q_dot, so D+ = D + dt D_dot + e with e the
second-order error of the step. With ``discretization="predictive"`` each row
remembers its prediction D + dt (J q_dot + zeta) and adds the error e measured
at the next step to its bound as e / dt (a one-step disturbance observer), so
the discrete closed loop obeys D_tilde+ >= (1 - eta_d dt) D_tilde to second
order. An e larger than the largest first-order change the step could make,
dt (||J|| ||q_dot|| + |zeta|), cannot be a discretization error (the
workspace or q jumped): it is ignored.
``discretization="plain"`` is the paper's row as written.

A failed solve, or non-finite input, returns q_dot = 0 and a status; it never
raises and never returns NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, Sequence

import math

import numpy as np

from .constraints import VFI, ConstraintReport, JointLimits
from .dq import Array
from .solvers import Backend, make_backend
from .tasks import pose_objective, rotation_error_jacobian, switching_rotation_error

HESSIAN_REGULARIZATION = 1e-9
"""Added to the Hessian diagonal so it is positive definite even for a weight of 0."""


class Target(NamedTuple):
    """Desired tool pose of one robot: translation t_d (m) and rotation r_d (wxyz)."""

    t_d: Array
    r_d: Array


@dataclass
class QPParameters:
    """Problem (6) parameters. Gains are continuous-time rates in 1/s.

    alpha: translation vs rotation weight in [0, 1]; beta: robot 1 vs robot 2
    weight in [0, 1] (``weights`` overrides it for any number of robots; they
    must sum to 1); eta: tracking gain (1/s); eta_d: VFI gain (1/s);
    dt: control period (s).
    """

    alpha: float = 0.99
    beta: float = 0.5
    eta: float = 50.0
    eta_d: float = 10.0
    dt: float = 1e-3
    weights: list[float] | None = None

    def robot_weights(self, p: int) -> list[float]:
        if self.weights is not None:
            if len(self.weights) != p:
                raise ValueError(f"weights has {len(self.weights)} entries, need one per robot ({p})")
            return list(self.weights)
        if p == 1:
            return [1.0]
        if p == 2:
            return [self.beta, 1.0 - self.beta]
        return [1.0 / p] * p

    def validate(self, p: int) -> None:
        for name in ("alpha", "beta"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be in [0, 1], got {v!r}")
        for name in ("eta", "eta_d", "dt"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if self.eta_d * self.dt >= 1.0:
            raise ValueError(f"eta_d * dt must be < 1 for a stable discrete VFI, got {self.eta_d * self.dt}")
        w = self.robot_weights(p)
        if any(not np.isfinite(x) or x < 0.0 for x in w) or abs(sum(w) - 1.0) > 1e-9:
            raise ValueError(f"robot weights must be >= 0 and sum to 1, got {w}")


class StepResult(NamedTuple):
    q_dot: list[Array]  # per robot, rad/s or m/s; zeros when not ok
    ok: bool
    status: str
    solve_time: float  # s
    t_tilde: list[Array]  # per robot translation error t - t_d (m)
    r_tilde: list[Array]  # per robot switching rotation error (vec4)
    constraints: list[ConstraintReport]


@dataclass
class TeleopQP:
    """Problem (6) over robots with ``dofs[i]`` joints each.

    ``Lambda[i]`` is the diagonal of robot i's damping matrix (Lambda_R and
    Lambda_F blocks, Sec. IV-A-3); ``limits[i]`` its JointLimits (or None);
    ``constraints`` the VFIs, enabled or not.
    """

    dofs: Sequence[int]
    Lambda: Sequence[Array]
    limits: Sequence[JointLimits | None]
    constraints: list[VFI] = field(default_factory=list)
    params: QPParameters = field(default_factory=QPParameters)
    solver: str = "piqp"
    discretization: Literal["predictive", "plain"] = "predictive"

    def __post_init__(self):
        self.offsets = np.concatenate([[0], np.cumsum(self.dofs)]).astype(int)
        self.N = int(self.offsets[-1])
        self.params.validate(len(self.dofs))
        self._backend: Backend = make_backend(self.solver)
        self._prediction: dict[tuple[str, int], tuple[float, float]] = {}
        self._unbounded = np.full(self.N, np.inf)  # robots without limits

    def set_solver(self, name: str) -> None:
        self._backend = make_backend(name)  # raises ValueError for an unknown name
        self.solver = name

    def reset(self) -> None:
        """Forget the discretization predictions (after a reset or a jump of q)."""
        self._prediction.clear()

    def _fail(self, status: str, t_tilde, r_tilde, reports, solve_time=0.0) -> StepResult:
        zeros = [np.zeros(n) for n in self.dofs]
        return StepResult(zeros, False, status, solve_time, t_tilde, r_tilde, reports)

    def step(self, q: Sequence[Array], kins: Sequence[Any], targets: Sequence[Target]) -> StepResult:
        with np.errstate(invalid="ignore", over="ignore"):  # non-finite input is reported, not warned
            return self._step(q, kins, targets)

    def _step(self, q: Sequence[Array], kins: Sequence[Any], targets: Sequence[Target]) -> StepResult:
        """One control step: (H, f, W, w, lb, ub) from the kinematics, then the solve.

        ``kins[i]`` has ``tip`` (Point), ``rotation`` (Rotation) and ``shaft``
        (Segment) of robot i at ``q[i]``; ``targets[i]`` its desired pose.
        """
        p = len(self.dofs)
        P = self.params
        dt = P.dt
        t_tilde: list[Array] = []
        r_tilde: list[Array] = []
        # --- objective -------------------------------------------------------
        H = np.zeros((self.N, self.N))
        f = np.zeros(self.N)
        weights = P.robot_weights(p)
        for i in range(p):
            k, tgt = kins[i], targets[i]
            tt = k.tip.t - tgt.t_d
            rt = switching_rotation_error(k.rotation.r, tgt.r_d)
            t_tilde.append(tt)
            r_tilde.append(rt)
            N_r = rotation_error_jacobian(tgt.r_d, k.rotation.J_r)
            obj = pose_objective(k.tip.J_t, tt, N_r, rt, self.Lambda[i], P.alpha, P.eta, weights[i])
            a, b = self.offsets[i], self.offsets[i + 1]
            H[a:b, a:b] = obj.H
            f[a:b] = obj.f
        H.flat[:: self.N + 1] += HESSIAN_REGULARIZATION
        # --- joint limits as bounds ---------------------------------------------
        lb = -self._unbounded
        ub = self._unbounded.copy()
        for i, lim in enumerate(self.limits):
            if lim is not None:
                a, b = self.offsets[i], self.offsets[i + 1]
                lb[a:b], ub[a:b] = lim.bounds(np.asarray(q[i], dtype=float), dt)
        # --- VFI rows ---------------------------------------------------------
        rows, keys = [], []
        for c in self.constraints:
            if not c.enabled:
                continue
            for j, row in enumerate(c.rows(kins)):
                rows.append(row)
                keys.append((c.id, j))
        reports = [c.report() for c in self.constraints]
        m = len(rows)
        W = np.zeros((m, self.N))
        w = np.zeros(m)
        J_rows = np.zeros((m, self.N))
        zeta = np.zeros(m)
        D = np.zeros(m)
        for r, row in enumerate(rows):
            for i, J in row.J.items():
                J_rows[r, self.offsets[i]:self.offsets[i + 1]] = J
            zeta[r] = row.zeta
            D[r] = row.D
            e = 0.0
            if self.discretization == "predictive":
                pred = self._prediction.get(keys[r])
                if pred is not None:
                    e = row.D - pred[0]
                    if abs(e) > pred[1]:
                        e = 0.0
            W[r] = row.sign * J_rows[r]
            w[r] = -row.sign * (P.eta_d * (row.D - row.D_safe) + row.zeta - row.D_safe_dot + e / dt)
        # one sum is finite iff every entry is (a NaN or inf anywhere propagates)
        q_sum = sum(float(np.sum(qi)) for qi in q)
        if not math.isfinite(float(H.sum() + f.sum() + W.sum() + w.sum()) + q_sum):
            self._prediction.clear()
            return self._fail("non-finite input (q, target or kinematics): holding still", t_tilde, r_tilde, reports)
        # row scaling: the same feasible set, better conditioned for the solver
        norms = np.sqrt(np.einsum("ij,ij->i", W, W))
        scale = np.where(norms > 1e-12, 1.0 / np.maximum(norms, 1e-300), 1.0)
        sol = self._backend.solve(H, f, W * scale[:, None], w * scale, lb, ub)
        if sol.x is None:
            q_dot = np.zeros(self.N)
        else:
            q_dot = sol.x
        # --- remember each row's one-step prediction ------------------------
        self._prediction = {}
        if self.discretization == "predictive":
            step = dt * (J_rows @ q_dot + zeta)
            bound = dt * (norms * math.sqrt(q_dot @ q_dot) + np.abs(zeta)) + 1e-15
            for r, key in enumerate(keys):
                self._prediction[key] = (D[r] + step[r], bound[r])
        if sol.x is None:
            return self._fail(f"QP failed ({sol.status}): holding still", t_tilde, r_tilde, reports, sol.solve_time)
        q_dots = [q_dot[self.offsets[i]:self.offsets[i + 1]].copy() for i in range(p)]
        return StepResult(q_dots, True, "solved", sol.solve_time, t_tilde, r_tilde, reports)
