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
order. The feedback is used only when the robots executed the commanded step
(q = q_prev + dt q_dot_prev to 10 % of the step) and e is smaller than the
largest first-order change the step could make, dt (||J|| ||q_dot|| + |zeta|);
otherwise (a held robot, a jump of q or of the workspace) the row is plain.
``discretization="plain"`` is the paper's row as written.

A failed solve, or non-finite input, returns q_dot = 0 and a status; it never
raises and never returns NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, Sequence

import numpy as np

from .assembly import all_finite, predictions, robot_objective_into, vfi_inequalities
from .constraints import VFI, ConstraintReport, JointLimits
from .dq import Array
from .solvers import INF, Backend, make_backend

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
    """One step's outcome. ``constraints`` reports are computed when read."""

    q_dot: list[Array]  # per robot, rad/s or m/s; zeros when not ok
    ok: bool
    status: str
    solve_time: float  # s
    t_tilde: list[Array]  # per robot translation error t - t_d (m)
    r_tilde: list[Array]  # per robot switching rotation error (vec4)
    qp: "TeleopQP"

    @property
    def constraints(self) -> list[ConstraintReport]:
        """Distance, safe distance and violation of each constraint as measured in this step."""
        return self.qp.reports()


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
    solver: str = "daqp"
    discretization: Literal["predictive", "plain"] = "predictive"

    def __post_init__(self):
        self.Lambda = [np.ascontiguousarray(L, dtype=float) for L in self.Lambda]
        for i, (L, n) in enumerate(zip(self.Lambda, self.dofs)):
            if L.shape != (n,) or not np.all(np.isfinite(L)) or np.any(L < 0.0):
                raise ValueError(f"Lambda of robot {i} must be {n} finite values >= 0, got {L.tolist()}")
        self.offsets = np.concatenate([[0], np.cumsum(self.dofs)]).astype(int)
        self.N = int(self.offsets[-1])
        self.params.validate(len(self.dofs))
        self._backend: Backend = make_backend(self.solver)
        self._layout: tuple | None = None  # (constraint id, rows) of the last step's VFI rows
        self._pred = self._bound = np.zeros(0)
        self._q_next: tuple[Array, float] | None = None  # the q the last step commanded, and its size
        self._unbounded = np.full(self.N, INF)  # robots without limits

    def set_solver(self, name: str) -> None:
        self._backend = make_backend(name)  # raises ValueError for an unknown name
        self.solver = name

    def reset(self) -> None:
        """Forget the discretization predictions (after a reset or a jump of q)."""
        self._layout = None
        self._q_next = None

    def _executed(self, q: Array) -> bool:
        """Did the robots execute the last step, q = q_prev + dt q_dot_prev (to 10 % of the step)?
        Only then is a prediction error a discretization error: a robot that was held, saturated
        or not integrated would otherwise look like one and the bounds would wind up."""
        if self._q_next is None:
            return False
        q_next, step = self._q_next
        e = q - q_next
        return math.sqrt(float(e @ e)) <= 0.1 * step + 1e-12

    @staticmethod
    def _no_prediction(m: int) -> Array:
        return np.full(m, np.nan)

    def _fail(self, status: str, t_tilde, r_tilde, solve_time=0.0) -> StepResult:
        zeros = [np.zeros(n) for n in self.dofs]
        return StepResult(zeros, False, status, solve_time, t_tilde, r_tilde, self)

    def step(self, q: Sequence[Array], kins: Sequence[Any], targets: Sequence[Target]) -> StepResult:
        with np.errstate(invalid="ignore", over="ignore"):  # non-finite input is reported, not warned
            return self._step(q, kins, targets)

    def _step(self, q: Sequence[Array], kins: Sequence[Any], targets: Sequence[Target]) -> StepResult:
        p = len(self.dofs)
        P = self.params
        dt = P.dt
        off = self.offsets
        # --- objective: sum_i beta_i F_i ----------------------------------------
        H = np.zeros((self.N, self.N))
        f = np.zeros(self.N)
        weights = P.robot_weights(p)
        t_tilde: list[Array] = []
        r_tilde: list[Array] = []
        for i in range(p):
            k, tgt = kins[i], targets[i]
            tt, rt = robot_objective_into(
                H, f, off[i], k.tip.J_t, k.tip.t, np.asarray(tgt.t_d, dtype=float), k.rotation.J_r,
                k.rotation.r, np.asarray(tgt.r_d, dtype=float), self.Lambda[i], P.alpha, P.eta, weights[i],
                HESSIAN_REGULARIZATION,
            )
            t_tilde.append(tt)
            r_tilde.append(rt)
        # --- joint limits as bounds ---------------------------------------------
        q_all = np.concatenate([np.asarray(qi, dtype=float) for qi in q]) if p > 1 else np.asarray(q[0], dtype=float)
        lb = -self._unbounded
        ub = self._unbounded.copy()
        for i, lim in enumerate(self.limits):
            if lim is not None:
                lim.bounds_into(lb, ub, off[i], q_all[off[i]:off[i + 1]], dt)
        # --- VFI rows (eqs. 4, 5) -----------------------------------------------
        blocks = [(c, c.block(kins)) for c in self.constraints if c.enabled]
        layout = tuple((c.id, len(b.D)) for c, b in blocks)
        m = sum(k for _, k in layout)
        J = np.zeros((m, self.N))
        per_row: list[list[float]] = [[], [], []]  # D_safe, D_safe_dot, sign
        r0 = 0
        for c, b in blocks:
            k = len(b.D)
            for i, Jb in zip(c.robots, b.J):
                J[r0:r0 + k, off[i]:off[i + 1]] = Jb
            D_safe, D_safe_dot = c.D_safe()
            per_row[0] += [D_safe] * k
            per_row[1] += [D_safe_dot] * k
            per_row[2] += [c.sign] * k
            r0 += k
        D = np.concatenate([b.D for _, b in blocks]) if m else np.zeros(0)
        zeta = np.concatenate([b.zeta for _, b in blocks]) if m else np.zeros(0)
        predictive = (self.discretization == "predictive" and layout == self._layout
                      and self._executed(q_all))
        pred, bound = (self._pred, self._bound) if predictive else (self._no_prediction(m), self._no_prediction(m))
        W, w, norms = vfi_inequalities(J, D, zeta, np.array(per_row[0]), np.array(per_row[1]),
                                       np.array(per_row[2]), pred, bound, P.eta_d, dt)
        if not all_finite(H, f, W, w, q_all):
            self.reset()
            return self._fail("non-finite input (q, target or kinematics): holding still", t_tilde, r_tilde)
        sol = self._backend.solve(H, f, W, w, lb, ub)
        q_dot = sol.x if sol.x is not None else np.zeros(self.N)
        # --- remember each row's one-step prediction ------------------------------
        self._layout = layout
        if self.discretization == "predictive":
            self._pred, self._bound = predictions(J, D, zeta, q_dot, norms, dt)
            self._q_next = (q_all + dt * q_dot, dt * math.sqrt(float(q_dot @ q_dot)))
        if sol.x is None:
            return self._fail(f"QP failed ({sol.status}): holding still", t_tilde, r_tilde, sol.solve_time)
        q_dots = [q_dot[off[i]:off[i + 1]] for i in range(p)]
        return StepResult(q_dots, True, "solved", sol.solve_time, t_tilde, r_tilde, self)

    def reports(self) -> list[ConstraintReport]:
        """Distance, safe distance and violation of every constraint at the last step."""
        return [c.report() for c in self.constraints]
