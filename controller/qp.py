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

Assembly. By default the whole problem is built by one compiled call
(``compiled.assemble``) from the robots' flat kinematics blocks and a program of
the enabled rows, rebuilt only when a constraint or the limits change;
``assembly="reference"`` builds it from the constraint objects' ``block``
instead (the readable form; a test checks both give the same problem).

A failed solve, or non-finite input, returns q_dot = 0 and a status; it never
raises and never returns NaN.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, Sequence

import numpy as np

from . import compiled, gi
from .assembly import all_finite, predictions, robot_objective_into, vfi_inequalities
from .constraints import VFI, ConstraintReport, JointLimits, constraint_generation
from .dq import Array
from .layout import block_size, pack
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
    solve_time: float  # s: the solver call (gi: the one compiled call that assembles and solves)
    t_tilde: Sequence[Array]  # per robot translation error t - t_d (m)
    r_tilde: Sequence[Array]  # per robot switching rotation error (vec4)
    q_next: Sequence[Array]  # per robot q + dt q_dot: the commanded joint positions (q when not ok)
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
    solver: str = "gi"
    discretization: Literal["predictive", "plain"] = "predictive"
    assembly: Literal["compiled", "reference"] = "compiled"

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
        self._unbounded = np.full(self.N, INF)  # robots without limits
        if self.assembly not in ("compiled", "reference"):
            raise ValueError(f"assembly must be 'compiled' or 'reference', got {self.assembly!r}")
        sizes = [block_size(n) for n in self.dofs]
        self._block_off = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self._blocks_len = int(sum(sizes))
        self._dofs = np.asarray(self.dofs, dtype=np.int64)
        self._col_off = self.offsets.astype(np.int64)
        self._Lambda_all = np.concatenate(self.Lambda)
        self._slices = [slice(int(a), int(b)) for a, b in zip(self.offsets[:-1], self.offsets[1:])]
        self._weights: tuple[Any, Array] = (None, np.zeros(0))
        self._program: _CompiledProgram | None = None
        # the discretization feedback of both assemblies: each row's prediction and the q the last
        # step commanded (ws.pred, ws.bound, ws.q_next) and that step's size dt ||q_dot|| (-1: none)
        self._ws: compiled.Workspace | None = None
        self._q_step = -1.0

    def set_solver(self, name: str) -> None:
        self._backend = make_backend(name)  # raises ValueError for an unknown name
        self.solver = name

    def reset(self) -> None:
        """Forget the discretization predictions (after a reset or a jump of q)."""
        self._layout = None
        self._q_step = -1.0  # no commanded step to compare with

    def prediction_state(self) -> dict | None:
        """The discretization feedback carried to the next step (rows' predictions and the
        commanded q), as plain data; None when there is none. See ``set_prediction_state``."""
        ws = self._ws
        if self._layout is None or ws is None:
            return None
        q_next = [ws.q_next.tolist(), self._q_step] if self._q_step >= 0.0 else None
        return {"layout": [list(x) for x in self._layout], "pred": ws.pred.tolist(), "bound": ws.bound.tolist(),
                "q_next": q_next}

    def set_prediction_state(self, st: dict | None) -> None:
        """Restore ``prediction_state`` (on a QP over the same robots and constraints)."""
        self.reset()
        if st is None:
            return
        self._layout = tuple((cid, k) for cid, k in st["layout"])
        ws = self._workspace(len(st["pred"]))
        ws.pred[:], ws.bound[:] = st["pred"], st["bound"]
        if st["q_next"] is not None:
            ws.q_next[:] = st["q_next"][0]
            self._q_step = float(st["q_next"][1])

    def _workspace(self, m: int) -> compiled.Workspace:
        """The step's buffers for m VFI rows (kept while m stays the same)."""
        if self._ws is None or self._ws.m != m:
            self._ws = compiled.Workspace(self.N, m, len(self.dofs))
        return self._ws

    def _executed(self, q: Array) -> bool:
        """Did the robots execute the last step, q = q_prev + dt q_dot_prev (to 10 % of the step)?
        Only then is a prediction error a discretization error: a robot that was held, saturated
        or not integrated would otherwise look like one and the bounds would wind up."""
        if self._q_step < 0.0 or self._ws is None:
            return False
        e = q - self._ws.q_next
        return math.sqrt(float(e @ e)) <= 0.1 * self._q_step + 1e-12

    def _fail(self, status: str, q_all: Array, t_tilde, r_tilde, solve_time=0.0) -> StepResult:
        zeros = [np.zeros(n) for n in self.dofs]
        q_held = [np.array(q_all[s]) for s in self._slices]
        return StepResult(zeros, False, status, solve_time, t_tilde, r_tilde, q_held, self)

    def step(self, q: Sequence[Array], kins: Sequence[Any], targets: Sequence[Target]) -> StepResult:
        """One step of Problem (6) at joint positions q, kinematics kins (per robot: ``tip``,
        ``rotation``, ``shaft``, or a flat ``block``) and targets."""
        program = self._compiled_program() if self.assembly == "compiled" else None
        if program is not None:
            return self._step_compiled(q, kins, targets, program)
        with np.errstate(invalid="ignore", over="ignore"):  # non-finite input is reported, not warned
            return self._step_reference(q, kins, targets)

    # ------------------------------------------------------------------ compiled assembly
    def _compiled_program(self) -> _CompiledProgram | None:
        """The enabled rows as a ``compiled.Program`` (cached until a constraint, the
        limits or dt change); None when a constraint has no compiled form."""
        key = (constraint_generation(), tuple(self.constraints), tuple(self.limits), self.params.dt)
        cached = self._program
        if cached is None or cached.key != key:
            cached = self._program = _CompiledProgram.build(self, key)
        return cached if cached.program is not None else None

    def _weights_array(self) -> Array:
        P = self.params
        key = (P.beta, None if P.weights is None else tuple(P.weights))
        if self._weights[0] != key:
            self._weights = (key, np.array(P.robot_weights(len(self.dofs)), dtype=float))
        return self._weights[1]

    def _step_compiled(self, q, kins, targets, prog: _CompiledProgram) -> StepResult:
        p, N = len(self.dofs), self.N
        P = self.params
        blocks = np.concatenate([pack(k) for k in kins])  # a robot's own block, or packed from its fields
        if blocks.shape != (self._blocks_len,):
            raise ValueError(f"kinematics blocks have {blocks.size} values; robots with {list(self.dofs)} joints need "
                             f"{self._blocks_len}")
        q_all = np.concatenate(q)
        if q_all.dtype != np.float64:
            q_all = q_all.astype(float)
        tg = np.concatenate([a for t in targets for a in t])  # (7 p,): t_d, r_d per robot
        if tg.dtype != np.float64:
            tg = tg.astype(float)
        if q_all.shape != (N,) or tg.shape != (7 * p,):
            raise ValueError(f"q must be {list(self.dofs)} joint values and each target t_d (3,), r_d (4,) "
                             f"numbers, got {q_all.size} joint values and {tg.size} target values")
        pg = prog.program
        ws = self._workspace(len(pg.kind))
        remember = self.discretization == "predictive"
        predict = remember and prog.layout == self._layout and self._q_step >= 0.0
        self._layout = prog.layout
        out = np.empty(2 * N + 7 * p)  # fresh every step: q_dot, q_next, t_tilde, r_tilde
        args = (out, ws.buf, blocks, self._block_off, self._dofs, self._col_off, tg, self._Lambda_all,
                self._weights_array(), P.alpha, P.eta, HESSIAN_REGULARIZATION,
                q_all, prog.q_min, prog.q_max, prog.qd_max, prog.limit_gain,
                pg.kind, pg.robot_a, pg.robot_b, pg.params, pg.D_safe, pg.D_safe_dot, pg.sign,
                predict, self._q_step, P.eta_d, P.dt, INF, remember)
        if self._backend.name == "gi":  # assembly and solve in one compiled call (timed together)
            t0 = time.perf_counter()
            status, _, q_step = compiled.assemble_and_solve(*args)
            solve_time = time.perf_counter() - t0
            status_text = "solved" if status == 0 else f"gi: {gi.STATUS[max(status, 0)]}"
        else:
            status = compiled.assemble_into(*args[:-1])  # 0, or -1 for non-finite data
            status_text, q_step, solve_time = "solved", -1.0, 0.0
            if status == 0:
                x, status_text, solve_time = self._backend.solve_workspace(ws)
                x = x if x is not None else np.zeros(N)
                q_step = compiled.finish(out, ws.buf, len(pg.kind), p, q_all, x, P.dt, remember)
        prog.rows.D, prog.rows.feature = ws.D, ws.feature
        t_tilde = out[2 * N:2 * N + 3 * p].reshape(p, 3)
        r_tilde = out[2 * N + 3 * p:].reshape(p, 4)
        if status < 0:
            self.reset()
            return self._fail("non-finite input (q, target or kinematics): holding still", q_all, t_tilde, r_tilde)
        self._q_step = q_step
        if status_text != "solved":
            return self._fail(f"QP failed ({status_text}): holding still", q_all, t_tilde, r_tilde, solve_time)
        sl = self._slices
        return StepResult([out[s] for s in sl], True, "solved", solve_time, t_tilde, r_tilde,
                          [out[N + s.start:N + s.stop] for s in sl], self)

    # ------------------------------------------------------------------ reference assembly
    def _step_reference(self, q: Sequence[Array], kins: Sequence[Any], targets: Sequence[Target]) -> StepResult:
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
        ws = self._workspace(m)
        pred, bound = (ws.pred, ws.bound) if predictive else (np.full(m, np.nan), np.full(m, np.nan))
        W, w, norms = vfi_inequalities(J, D, zeta, np.array(per_row[0]), np.array(per_row[1]),
                                       np.array(per_row[2]), pred, bound, P.eta_d, dt)
        if not all_finite(H, f, W, w, q_all):
            self.reset()
            return self._fail("non-finite input (q, target or kinematics): holding still", q_all, t_tilde, r_tilde)
        return self._solve_reference(H, f, W, w, lb, ub, J, D, zeta, norms, q_all, layout, t_tilde, r_tilde)

    def _solve_reference(self, H, f, W, w, lb, ub, J, D, zeta, norms, q_all, layout, t_tilde, r_tilde) -> StepResult:
        """Solve, remember each row's one-step prediction, split q_dot per robot."""
        dt = self.params.dt
        sol = self._backend.solve(H, f, W, w, lb, ub)
        q_dot = sol.x if sol.x is not None else np.zeros(self.N)
        q_next = q_all + dt * q_dot
        self._layout = layout
        if self.discretization == "predictive":
            ws = self._workspace(len(D))
            ws.pred[:], ws.bound[:] = predictions(J, D, zeta, q_dot, norms, dt)
            ws.q_next[:] = q_next
            self._q_step = dt * math.sqrt(float(q_dot @ q_dot))
        if sol.x is None:
            return self._fail(f"QP failed ({sol.status}): holding still", q_all, t_tilde, r_tilde, sol.solve_time)
        return StepResult([q_dot[s] for s in self._slices], True, "solved", sol.solve_time, t_tilde, r_tilde,
                          [q_next[s] for s in self._slices], self)

    def reports(self) -> list[ConstraintReport]:
        """Distance, safe distance and violation of every constraint at the last step."""
        return [c.report() for c in self.constraints]


class _Rows:
    """The last compiled step's D and closest features; constraints read their rows here."""

    D: Array = np.zeros(0)
    feature: Array = np.zeros(0, dtype=np.int64)


class _CompiledProgram(NamedTuple):
    key: tuple
    program: compiled.Program | None  # None: a constraint has no compiled form
    layout: tuple  # (constraint id, rows) per enabled constraint, as the reference assembly
    rows: _Rows
    q_min: Array
    q_max: Array
    qd_max: Array
    limit_gain: Array  # (p,) damper gain, -1 for a robot without limits

    @classmethod
    def build(cls, qp: TeleopQP, key: tuple) -> _CompiledProgram:
        N, off, dt = qp.N, qp.offsets, qp.params.dt
        q_min, q_max, qd_max = np.zeros(N), np.zeros(N), np.ones(N)
        gain = np.full(len(qp.dofs), -1.0)
        for i, lim in enumerate(qp.limits):
            if lim is not None:
                s = slice(off[i], off[i + 1])
                q_min[s], q_max[s], qd_max[s] = lim.q_min, lim.q_max, lim.qd_max
                gain[i] = min(lim.k, 1.0 / dt)
        rows = _Rows()
        parts, layout, r0 = [], [], 0
        for c in qp.constraints:
            if not c.enabled:
                continue
            pr = c.program_rows()
            if pr is None:
                return cls(key, None, (), rows, q_min, q_max, qd_max, gain)
            k = len(pr.params)
            a = c.robots[0]
            b = c.robots[1] if len(c.robots) > 1 else a
            if not (0 <= a < len(qp.dofs) and 0 <= b < len(qp.dofs)):
                raise ValueError(f"constraint {c.id!r} couples robots {c.robots}; the QP has robots 0..{len(qp.dofs) - 1}")
            D_safe, D_safe_dot = c.D_safe()
            parts.append((np.full(k, pr.kind), np.full(k, a), np.full(k, b), pr.params,
                          np.full(k, D_safe), np.full(k, D_safe_dot), np.full(k, c.sign)))
            c._source = (rows, r0, k, pr.labels)
            layout.append((c.id, k))
            r0 += k
        if parts:
            cols = [np.concatenate(x) for x in zip(*parts)]
            kind, ra, rb = (x.astype(np.int64) for x in cols[:3])
            program = compiled.Program(kind, ra, rb, np.ascontiguousarray(cols[3], dtype=float), *cols[4:])
        else:
            e = np.zeros(0)
            ei = np.zeros(0, dtype=np.int64)
            program = compiled.Program(ei, ei, ei, np.zeros((0, compiled.PARAMS)), e, e, e)
        return cls(key, program, tuple(layout), rows, q_min, q_max, qd_max, gain)
