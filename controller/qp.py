"""The centralized teleoperation QP, Problem (6), for p >= 1 robots.

    min_{q_dot}  sum_i beta_i F_i(q_dot_i)     subject to  W q_dot <= w,  lb <= q_dot <= ub

with F_i of ``tasks.pose_objective``, beta_1 = beta and beta_2 = 1 - beta for
two robots (any weights summing to 1 for p robots), W q_dot <= w the VFI rows
(eqs. 4, 5) and the joint limits as bounds. q_dot stacks the robots' joint
velocities (eq. 1); a constraint coupling two robots fills both robots' columns.

Discretization. The VFI rows bound the continuous derivative D_dot, but the
robot moves in steps q+ = q + dt q_dot, so D+ = D + dt D_dot + eps with eps the
second-order error of the step, (dt^2 / 2) q_dot^T (d^2 D / dq^2) q_dot + O(dt^3). With
``discretization="predictive"`` each row remembers its prediction D + dt (J q_dot + zeta),
measures its error eps_k at the next step and adds e_k / dt to its bound, with

    e_k = eps_k + sign |eps_k - eps_(k-1)|          (``assembly.feedback``)

eps_k a one-step disturbance observer, |eps_k - eps_(k-1)| its margin: how much the error
changed in the last step, taken on the safe side (sign -1, restricted: e smaller; +1, safe:
larger). A row at its bound then obeys, for a restricted zone (D_tilde = D - D_safe),

    D_tilde_(k+1) >= (1 - eta_d dt) D_tilde_k + r_k,   r_k = eps_(k+1) - e_k >= eps_(k+1) - 2 eps_k + eps_(k-1)

so from D_tilde >= 0 it stays >= -max |second difference of eps| / (eta_d dt): the residual
is the error's second difference (O(dt^4) along a smooth motion). Without the margin it is
the first difference (the observer lags one step), which a tool sliding along a constraint
makes a steady ramp, accumulated 1 / (eta_d dt) = 100 times at dt = 1 ms, eta_d = 10/s: up to
1.5 um past a shaft in random peg-transfer episodes (README, "The VFI bound"). The margin is
zero while eps is steady; it costs a tool |eps_k - eps_(k-1)| / (eta_d dt) of distance while
eps ramps. The feedback is used only when the robots executed the commanded step
(q = q_prev + dt q_dot_prev to 10 % of the step) and eps is smaller than the largest
first-order change the step could make, dt (||J|| ||q_dot|| + |zeta|); otherwise (a held
robot, a jump of q or of the workspace) the row is plain, and the next step has no margin
(no eps_(k-1)). ``discretization="plain"`` is the paper's row as written.

Assembly. The whole problem is built, solved and booked by one compiled call
(``compiled.step_gi``, ``daqp_native.step_daqp``) from the robots' flat kinematics
blocks and the QP's program (``program``: its enabled rows and limits as arrays,
rebuilt only when one of its own constraints, its limits or dt change). Other
solvers are called from Python between ``compiled.assemble_step`` and ``finish_step``.

A failed solve, or non-finite input, returns q_dot = 0 and a status; it never
raises and never returns NaN.
"""


from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, Sequence

import numpy as np

from . import compiled, daqp_native, gi, program
from .constraints import VFI, ConstraintReport, JointLimits, report
from .distances import FEATURES
from .dq import Array
from .layout import (
    ALPHA,
    DT,
    ETA,
    ETA_D,
    GAIN_COLS,
    GAIN_LIMIT,
    GAIN_WEIGHT,
    INF,
    REG,
    SETTINGS,
    block_size,
    pack,
    robot_table,
)
from .solvers import INF as SOLVER_INF
from .solvers import Backend, make_backend
from .step_buffers import StepBuffers

HESSIAN_REGULARIZATION = 1e-9
"""Added to the Hessian diagonal so it is positive definite even for a weight of 0."""
NON_FINITE = "non-finite input (q, target or kinematics): holding still"
ACTIVE_TOL = 1e-6
"""A VFI row binds the solution when its slack w - W q_dot is at most this (rows have unit
norm, so it is a rate: m/s or rad/s; an active-set solver leaves ~1e-15 on binding rows)."""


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


GI, DAQP, PYTHON = 0, 1, 2
"""``Prepared.backend``: which call solves a step."""


class Prepared(NamedTuple):
    """The arrays of one compiled step besides q, targets and blocks (``TeleopQP.prepare``).

    The program and its tables, the step buffer ``buf`` and DAQP's ``structs``, gains, settings,
    whether the rows' predictions may be used and kept, and the ``backend``.
    """

    program: program.Program
    buf: Array
    structs: Array
    gains: Array
    joints: Array
    kinds: Array
    rows: Array
    settings: Array
    predict: bool
    remember: bool
    backend: int


class StepResult(NamedTuple):
    """One step's outcome. It holds its own data: nothing in it changes after the step."""

    q_dot: list[Array]  # per robot, rad/s or m/s; zeros when not ok
    ok: bool
    status: str
    solve_time: float  # s: the compiled call that assembles and solves (gi, daqp), else the solver call
    t_tilde: Sequence[Array]  # per robot translation error t - t_d (m)
    r_tilde: Sequence[Array]  # per robot switching rotation error (vec4)
    q_next: Sequence[Array]  # per robot q + dt q_dot: the commanded joint positions (q when not ok)
    D: Array  # (m,) each VFI row's D at this step (m or m^2), rows as in spans
    feature: Array  # (m,) each row's closest feature (index into distances.FEATURES; segment pairs)
    spans: tuple[program.RowSpan, ...]  # each constraint's rows and report data at this step

    @property
    def constraints(self) -> list[ConstraintReport]:
        """Distance, safe distance and violation of each constraint as measured in this step.

        A disabled constraint was not measured: distance NaN.
        """
        out = []
        for s in self.spans:
            D = self.D[s.start:s.start + s.rows]
            labels = s.labels if s.labels is not None else [
                FEATURES[int(k)] for k in self.feature[s.start:s.start + s.rows]]
            out.append(report(s.id, s.enabled, s.d_safe, s.squared, s.sign, D.tolist(), labels))
        return out


@dataclass
class TeleopQP:
    """Problem (6) over robots with ``dofs[i]`` joints each.

    ``Lambda[i]`` is the diagonal of robot i's damping matrix (Lambda_R and
    Lambda_F blocks, Sec. IV-A-3); ``limits[i]`` its JointLimits (or None);
    ``constraints`` the VFIs, enabled or not (``limits`` and ``constraints`` may be
    assigned new lists; a change of one of them, or of a constraint, rebuilds the
    program at the next step). ``solver``: a name of ``solvers.available_solvers()``.
    ``Lambda`` and ``dofs`` are fixed at construction.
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
        if self.discretization not in ("predictive", "plain"):
            raise ValueError(f"discretization must be 'predictive' or 'plain', got {self.discretization!r}")
        p = len(self.dofs)
        self.offsets = np.concatenate([[0], np.cumsum(self.dofs)]).astype(int)
        self.N = int(self.offsets[-1])
        self.params.validate(p)
        self._backend: Backend = make_backend(self.solver)
        self.robot_table = robot_table(list(self.dofs))
        self._blocks_len = int(sum(block_size(n) for n in self.dofs))
        self._views: dict[int, tuple] = {}  # slices of ``out`` per number of rows
        self._program: program.Program | None = None
        self.program_builds = 0  # how many times this QP built its program (see ``_current_program``)
        self._settings_key: tuple | None = None
        self._settings = np.zeros(SETTINGS)
        self._gains = np.zeros((p, GAIN_COLS))
        self._buffers: StepBuffers | None = None
        self._structs = np.zeros(0, dtype=np.int64)  # DAQP's C structs (daqp_native)
        self._layout: tuple | None = None  # the rows of the last step, (id, rows) per enabled constraint

    def set_solver(self, name: str) -> None:
        self._backend = make_backend(name)  # raises ValueError for an unknown name
        self.solver = name

    def reset(self) -> None:
        """Forget the discretization predictions (after a reset or a jump of q)."""
        self._layout = None
        if self._buffers is not None:
            self._buffers.step[0] = -1.0  # no commanded step to compare with

    def prediction_state(self) -> dict | None:
        """The discretization feedback carried to the next step, as plain data (or None).

        The rows' predictions, their last errors (None: none) and the commanded q; None when
        there is none. See ``set_prediction_state``.
        """
        buffers = self._buffers
        if self._layout is None or buffers is None:
            return None
        q_next = [buffers.q_next.tolist(), float(buffers.step[0])] if buffers.step[0] >= 0.0 else None
        return {"layout": [list(x) for x in self._layout], "pred": buffers.pred.tolist(),
                "bound": buffers.bound.tolist(), "err": [None if e != e else e for e in buffers.err.tolist()],
                "q_next": q_next}

    def set_prediction_state(self, st: dict | None) -> None:
        """Restore ``prediction_state`` (on a QP over the same robots and constraints)."""
        self.reset()
        if st is None:
            return
        self._layout = tuple((cid, k) for cid, k in st["layout"])
        buffers = self._buffers_for(len(st["pred"]))
        buffers.pred[:], buffers.bound[:] = st["pred"], st["bound"]
        buffers.err[:] = [np.nan if e is None else e for e in st.get("err", [None] * len(st["pred"]))]
        if st["q_next"] is not None:
            buffers.q_next[:] = st["q_next"][0]
            buffers.step[0] = float(st["q_next"][1])

    def last_problem(self) -> tuple[Array, Array, Array, Array, Array, Array] | None:
        """Copies of the last step's (H, f, W, w, lb, ub); None before the first step.

        Problem (6) as the solver got it, with W, w the row-normalised VFI rows (eqs. 4, 5).
        """
        return None if self._buffers is None else self._buffers.problem()

    def active_rows(self, tol: float = ACTIVE_TOL) -> Array:
        """Which VFI rows bind the last step's solution (w - W q_dot <= tol).

        In the order of the step's rows (``StepResult.spans``); meaningful after a step that was ok.
        """
        buffers = self._buffers
        if buffers is None:
            return np.zeros(0, dtype=bool)
        return buffers.w - buffers.W @ buffers.x <= tol

    def _buffers_for(self, m: int) -> StepBuffers:
        """The step's buffers for m VFI rows (kept while m stays the same)."""
        if self._buffers is None or self._buffers.m != m:
            self._buffers = StepBuffers(self.N, m, len(self.dofs))
            self._structs = daqp_native.structs(self.N, m) if daqp_native.AVAILABLE else self._structs
        return self._buffers

    def _current_program(self) -> program.Program:
        """The program of this QP's constraints and limits, rebuilt when one of them changed."""
        prog = self._program
        if prog is None or prog.key != program.key(self.constraints, self.limits, self.params.dt):
            prog = self._program = program.build(self.constraints, self.limits, self.dofs, self.Lambda,
                                                 self.params.dt)
            self.program_builds += 1
        return prog

    def _settings_for(self, prog: program.Program) -> tuple[Array, Array]:
        """(settings, robot gains) arrays of the current parameters (rebuilt when they change)."""
        P = self.params
        k = (prog, P.alpha, P.beta, P.eta, P.eta_d, P.dt, None if P.weights is None else tuple(P.weights))
        if k != self._settings_key:
            s = self._settings
            s[ALPHA], s[ETA], s[ETA_D], s[DT], s[REG], s[INF] = P.alpha, P.eta, P.eta_d, P.dt, \
                HESSIAN_REGULARIZATION, SOLVER_INF
            self._gains[:, GAIN_WEIGHT] = P.robot_weights(len(self.dofs))
            self._gains[:, GAIN_LIMIT] = prog.limit_gain
            self._settings_key = k
        return self._settings, self._gains

    def _inputs(self, q, kins, targets) -> tuple[Array, Array, Array]:
        """(q, targets, blocks) as the flat arrays of the compiled step; ValueError for wrong sizes."""
        blocks = np.concatenate([pack(k) for k in kins])  # a robot's own block, or packed from its fields
        if blocks.shape != (self._blocks_len,):
            raise ValueError(f"kinematics blocks have {blocks.size} values; robots with {list(self.dofs)} joints need "
                             f"{self._blocks_len}")
        q_all = np.concatenate(q)
        tg = np.concatenate([a for t in targets for a in t])  # (7 p,): t_d, r_d per robot
        if q_all.dtype != np.float64:
            q_all = q_all.astype(float)
        if tg.dtype != np.float64:
            tg = tg.astype(float)
        if q_all.shape != (self.N,) or tg.shape != (7 * len(self.dofs),):
            raise ValueError(f"q must be {list(self.dofs)} joint values and each target t_d (3,), r_d (4,) "
                             f"numbers, got {q_all.size} joint values and {tg.size} target values")
        return q_all, tg, blocks

    def prepare(self) -> Prepared:
        """What one compiled step reads besides q, targets and blocks (``Prepared``).

        The program and settings are rebuilt only when they changed. Call once per step.
        """
        prog = self._current_program()
        buffers = self._buffers_for(len(prog.kinds))
        settings, gains = self._settings_for(prog)
        remember = self.discretization == "predictive"
        predict = remember and prog.layout == self._layout
        self._layout = prog.layout
        return Prepared(prog, buffers.buf, self._structs, gains, prog.joints, prog.kinds, prog.rows, settings, predict,
                        remember, self.compiled_backend())

    def compiled_backend(self) -> int:
        """Which compiled call solves: GI, DAQP, or PYTHON (another solver, from Python)."""
        name = self._backend.name
        if name == "gi":
            return GI
        return DAQP if name == "daqp" and daqp_native.AVAILABLE else PYTHON

    def step(self, q: Sequence[Array], kins: Sequence[Any], targets: Sequence[Target]) -> StepResult:
        """One step of Problem (6) at joint positions q, kinematics kins and targets.

        ``kins``: per robot, a flat ``block``, or ``tip``, ``rotation``, ``shaft``.
        """
        pre = self.prepare()
        q_all, tg, blocks = self._inputs(q, kins, targets)
        out = np.empty(self.out_size(pre))  # fresh every step: the result's own data
        args = (q_all, tg, blocks, self.robot_table, pre.gains, pre.joints, pre.kinds, pre.rows, pre.settings,
                pre.predict)
        t0 = time.perf_counter()
        if pre.backend == GI:
            finite, code = compiled.step_gi(out, pre.buf, *args, pre.remember)
        elif pre.backend == DAQP:
            finite, code = daqp_native.step_daqp(out, pre.buf, pre.structs, *args, pre.remember)
        else:
            finite, status, solve_time = compiled.assemble_step(out, pre.buf, *args), "solved", 0.0
            if finite:
                sol = self._backend.solve_buffers(self._buffers)
                self._buffers.x[:] = 0.0 if sol.x is None else sol.x
                compiled.finish_step(out, pre.buf, q_all, self.params.dt, pre.remember)
                status, solve_time = sol.status, sol.solve_time
            return self.result(out, pre, finite, status, solve_time)
        return self.result(out, pre, finite, code, time.perf_counter() - t0)

    def solved(self, pre: Prepared, finite: bool, code: int) -> bool:
        """Did a compiled step (``pre.backend`` GI or DAQP) with this outcome solve?"""
        return finite and (code == gi.SOLVED if pre.backend == GI else code >= 1)

    def step_buffer(self) -> Array:
        """The last step's step buffer (``step_buffers``; empty before the first step)."""
        return np.zeros(0) if self._buffers is None else self._buffers.buf

    def out_size(self, pre: Prepared) -> int:
        """Length of a step's ``out`` array (``compiled.out_size``)."""
        return compiled.out_size(self.N, len(pre.kinds), len(self.dofs))

    def result(self, out: Array, pre: Prepared, finite: bool, code: int | str, solve_time: float) -> StepResult:
        """The StepResult of a step's ``out`` (``compiled.finish``), as views of it.

        ``code``: the compiled solver's exit code, or a Python solver's status.
        """
        if pre.backend == GI:
            status = "solved" if code == gi.SOLVED else f"gi: {gi.STATUS[code]}"
        elif pre.backend == DAQP:
            status = "solved" if code >= 1 else f"daqp: {daqp_native.EXITFLAGS.get(code, f'exit flag {code}')}"
        else:
            status = code
        return self._result(out, pre.program, finite, status, solve_time)

    def _result(self, out: Array, prog: program.Program, finite: bool, status: str, solve_time: float) -> StepResult:
        """The StepResult of a step's ``out`` (``compiled.finish``), as views of it."""
        views = self._views.get(len(prog.kinds))
        if views is None:
            views = self._views[len(prog.kinds)] = compiled.out_views(self.dofs, len(prog.kinds))
        q_dot, q_next, t_tilde, r_tilde, D, feature = views
        p = len(self.dofs)
        if not finite:
            self.reset()
            status = NON_FINITE
        elif status != "solved":
            status = f"QP failed ({status}): holding still"
        return StepResult([out[s] for s in q_dot], finite and status == "solved", status, solve_time,
                          out[t_tilde].reshape(p, 3), out[r_tilde].reshape(p, 4), [out[s] for s in q_next],
                          out[D], out[feature], prog.spans)
