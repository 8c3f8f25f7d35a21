"""Session: one scene's simulated teleoperation, stepped deterministically.

A Session owns the robots' q, the masters (``masters``: poses, inputs, teleoperation states,
jaws), the operator's presence, the parameters, the constraints, the camera and time.
``step()`` advances one control period:

    camera pose (a camera carried by a robot) -> registration of the camera-registered masters
    operator present, clutch, alignment -> each master's state (controller.follow)
    master pose -> mapping (registration, motion scale, holding, locks) -> desired tool poses
    q -> kinematics -> Problem (6) -> q_dot -> q += q_dot dt
    impedance, eq. (7) -> force per following master; its jaw toward its command at jaw_rate

Inputs are ``commands`` (checked against the scene when they are built) given to ``apply``;
the same scene, commands and number of steps give the same q bit for bit. ``apply`` and
``snapshot`` take the session's lock, so a control thread and other threads can share it.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from controller import FOLLOW_STATES, VFI, CartesianImpedance, QPParameters, Target, TeleopQP
from controller import layout as lay
from controller.dq import qmul
from controller.solvers import available_solvers

from . import commands as cmd
from .camera import scene_camera_pose
from .masters import Master, build_masters
from .period import PeriodLayout
from .rig import Rig
from .scene import Scene, load_scene
from .snapshot import CameraState, ConstraintState, Params, Pose, RobotState, Snapshot, SolverState
from .snapshot import as_tuple as _tuple

MASTER_VELOCITY_TIME_CONSTANT = 0.02
"""s: low-pass filter on the master velocity used by the viscosity term of eq. (7)
(the browser sends poses at <= 20 Hz; a raw difference would spike)."""


class DeferredSnapshot(NamedTuple):
    """A snapshot without its constraint states, and the kinematics it was taken at."""

    snapshot: Snapshot
    kins: list


class Session(cmd.CommandMethods):
    """One scene, simulated. Build with ``Session(scene)`` or ``Session.from_id(id)``."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.rig = Rig(scene)
        self.robots = self.rig.robots
        self.lock = threading.RLock()
        self._log: list[dict] | None = None
        self.commands = 0  # commands a control loop has applied (its journal's count; period_row writes it)
        self._period: PeriodLayout | None = None
        self._plan: list[tuple] | None = None
        self.built = dict(zip((cs.id for cs in scene.constraints), self.rig.build_constraints()))
        self.constraints = [b for b in self.built.values() if isinstance(b, VFI)]
        c = scene.controller
        self.params = QPParameters(alpha=c.alpha, beta=c.beta, eta=c.eta, eta_d=c.eta_d, dt=c.dt)
        Lambda = [np.where(r.forceps_mask, c.Lambda_F, c.Lambda_R).astype(float) for r in self.robots]
        self.qp = TeleopQP([r.n for r in self.robots], Lambda, [None] * len(self.robots), self.constraints,
                           self.params, solver=c.solver, discretization=c.discretization)
        self._reset(cmd.Reset())

    @classmethod
    def from_id(cls, scene_id: str) -> Session:
        return cls(load_scene(scene_id))

    # ------------------------------------------------------------------ commands
    def apply(self, command: cmd.Command) -> None:
        """Apply a command built by ``commands`` (checked there; applying it cannot fail)."""
        with self.lock:
            if self._log is not None:
                self._log_event(command)
            self._HANDLERS[type(command)](self, command)

    def step(self, n: int = 1) -> None:
        """Advance n control periods."""
        self.apply(cmd.step(n))

    def _reset(self, c: cmd.Reset) -> None:
        sc = self.scene
        self.t, self.steps, self.failed_solves = 0.0, 0, 0
        self.q = [q.copy() for q in self.rig.q_home]
        self.enabled = {cs.id: cs.enabled for cs in sc.constraints}
        for v in self.constraints:
            v.enabled = self.enabled[v.id]
        self.specs = {cs.id: cs for cs in sc.constraints}  # as the scene says; live edits replace them
        for cs in sc.constraints:
            cs.update(self.built[cs.id], sc.world)
        self._set_limits()
        ctl = sc.controller
        self._set_qp_params(alpha=ctl.alpha, beta=ctl.beta, eta=ctl.eta, eta_d=ctl.eta_d)
        self.impedance = CartesianImpedance(sc.impedance.eta_f, sc.impedance.eta_V)
        if self.qp.solver != ctl.solver:
            self.qp.set_solver(ctl.solver)
        self.qp.reset()
        self.kins = [r.kinematics(q) for r, q in zip(self.robots, self.q)]
        self._camera_pose()
        self.masters: dict[str, Master] = build_masters(sc, self.rig, self.kins, self._frame_rotation)
        self.operator_present = not sc.require_operator
        self.targets = [Target(k.tip.t.copy(), k.rotation.r.copy()) for k in self.kins]  # masterless robots hold
        self.last = None
        self._refresh()  # engaged at the scene's start poses: the reset's poses below move the tools
        for pose in c.masters.values():
            self._pose(pose)

    # ------------------------------------------------------------------ teleoperation
    def _camera_pose(self) -> None:
        """The camera's world pose now (``camera``: (position, wxyz), None without a camera)."""
        self.camera = scene_camera_pose(self.scene, self.robots, self.q)

    def _frame_rotation(self, frame: str) -> np.ndarray:
        """World rotation of a registration frame: the world's (identity) or the camera's."""
        return self.camera[1] if frame == "camera" else np.array([1.0, 0.0, 0.0, 0.0])

    def _follow_camera(self) -> None:
        """A camera carried by a robot moved: camera-registered masters map through its new pose."""
        old = self.camera[1]
        self._camera_pose()
        if not np.array_equal(old, self.camera[1]):
            for m in self.masters.values():
                if m.registration == "camera":
                    m.mapping.set_registration(qmul(self.camera[1], m.r_frame))

    def _refresh(self, m: Master | None = None) -> None:
        """Each master's (or ``m``'s) teleoperation state for the inputs now."""
        for x in ([m] if m is not None else self.masters.values()):
            x.follow.update(self.operator_present, x.clutch, x.position, x.wxyz, self.targets[x.robot].r_d)

    def _pose(self, c: cmd.SetMasterPose) -> None:
        m = self.masters[c.name]
        m.position, m.wxyz = np.array(c.position), np.array(c.wxyz)
        m.poses += 1
        if c.t is not None:
            m.stamp = c.t
        if c.jaw is not None:
            m.jaw_command = c.jaw
        if c.clutch is not None and c.clutch != m.clutch:
            self._clutch(cmd.SetClutch(c.name, c.clutch))

    def _clutch(self, c: cmd.SetClutch) -> None:
        m = self.masters[c.name]
        m.clutch = c.engaged
        self._refresh(m)

    def _jaw(self, c: cmd.SetJaw) -> None:
        self.masters[c.name].jaw_command = c.angle

    def _operator(self, c: cmd.SetOperatorPresent) -> None:
        self.operator_present = c.present
        self._refresh()

    def _locks(self, c: cmd.SetLocks) -> None:
        m = self.masters[c.name]
        t, r = m.mapping.locks
        m.follow.set_locks(t if c.translation is None else c.translation, r if c.rotation is None else c.rotation)
        self._refresh(m)

    def _alignment(self, c: cmd.SetAlignment) -> None:
        m = self.masters[c.name]
        f = m.follow
        f.set_alignment(c.mode or f.alignment, f.tolerance if c.tolerance is None else c.tolerance)
        self._refresh(m)

    def _registration(self, c: cmd.SetRegistration) -> None:
        m = self.masters[c.name]
        m.registration = c.frame
        m.mapping.set_registration(qmul(self._frame_rotation(c.frame), m.r_frame))

    def _params(self, c: cmd.SetParams) -> None:
        for key, v in c.values.items():
            if key == "solver":
                self.qp.set_solver(v)
            elif key == "motion_scale":
                for m in self.masters.values():
                    m.mapping.set_motion_scale(v)
            elif key in ("eta_f", "eta_V"):
                self.impedance = self.impedance._replace(**{key: v})
            else:
                self._set_qp_params(**{key: v})

    def _set_qp_params(self, **values: float) -> None:
        self.params = self.qp.params = dataclasses.replace(self.params, **values)

    def _constraint(self, c: cmd.SetConstraintEnabled) -> None:
        self.enabled[c.id] = c.enabled
        built = self.built[c.id]
        if isinstance(built, VFI):
            built.enabled = c.enabled
        self._set_limits()

    def _geometry(self, c: cmd.SetConstraintGeometry) -> None:
        spec = self.specs[c.id].edited(self.scene.world, c.values)
        spec.update(self.built[c.id], self.scene.world)
        self.specs[c.id] = spec

    def _set_limits(self) -> None:
        limits = [None] * len(self.robots)
        for cs in self.scene.constraints:
            if cs.kind == "joint-limits" and self.enabled[cs.id]:
                limits[self.scene.robot_index(cs.robots[0])] = self.built[cs.id]
        self.qp.limits = limits

    def _steps(self, c: cmd.Step) -> None:
        for _ in range(c.n):
            self._step_once()

    _HANDLERS = {cmd.Reset: _reset, cmd.SetMasterPose: _pose, cmd.SetClutch: _clutch, cmd.SetParams: _params,
                 cmd.SetConstraintEnabled: _constraint, cmd.SetConstraintGeometry: _geometry, cmd.Step: _steps,
                 cmd.SetJaw: _jaw, cmd.SetOperatorPresent: _operator, cmd.SetLocks: _locks,
                 cmd.SetAlignment: _alignment, cmd.SetRegistration: _registration}

    # ------------------------------------------------------------------ one control period
    def _step_once(self) -> None:
        dt = self.params.dt
        if self.camera is not None and self.scene.camera.robot is not None:
            self._follow_camera()
        self._refresh()
        for m in self.masters.values():
            t_d, r_d = m.mapping.desired(m.position, m.wxyz)
            self.targets[m.robot] = Target(t_d, r_d)
            m.move_jaw(self.scene.jaw_rate, dt)
        res = self.qp.step(self.q, self.kins, self.targets)
        if not res.ok:
            self.failed_solves += 1
        self.q = res.q_next  # q + dt q_dot (q when the step failed)
        self.kins = [r.kinematics(q) for r, q in zip(self.robots, self.q)]
        a = dt / (MASTER_VELOCITY_TIME_CONSTANT + dt)
        for m in self.masters.values():
            raw = (m.position - m.prev_position) / dt
            m.velocity = m.velocity + a * (raw - m.velocity)
            m.prev_position = m.position.copy()
            if m.following:
                t = self.kins[m.robot].block[lay_T]  # tip position: no primitive views built per step
                m.force = self.impedance.master_force(m.mapping, t, self.targets[m.robot].t_d, m.velocity)
            else:  # the hand is free: nothing couples it to the tool (the dVRK frees the MTM)
                m.force = np.zeros(3)
        self.last = res
        self.steps += 1
        self.t = self.steps * dt

    # ------------------------------------------------------------------ output
    def snapshot(self) -> Snapshot:
        """The state now, as typed immutable values (SI units)."""
        with self.lock:
            return self._snapshot(tuple(self._constraint_state(cs) for cs in self.scene.constraints))

    def deferred_snapshot(self) -> DeferredSnapshot:
        """The state now but for the constraint states, which ``complete_snapshot`` adds after
        the next step: a real-time loop spreads the cost of a snapshot over two periods."""
        with self.lock:
            return DeferredSnapshot(self._snapshot(()), self.kins)

    def complete_snapshot(self, d: DeferredSnapshot) -> Snapshot:
        """``d``'s snapshot with its constraint states, when this session has made exactly one
        step since: that step's QP measured the enabled constraints at ``d``'s kinematics (the
        same reports ``snapshot`` makes, from the QP's own rows); the others are measured there
        now. After anything else (a reset, a restore) the snapshot of now."""
        with self.lock:
            res = self.last
            if d.snapshot.steps + 1 != self.steps or res is None or not res.ok:
                return self.snapshot()
            measured = {rep.id: rep for rep in res.constraints if rep.enabled and math.isfinite(rep.distance)}
            q = [np.array(r.q) for r in d.snapshot.robots]
            states = []
            for cs in self.scene.constraints:
                rep = measured.get(cs.id) if self.enabled[cs.id] else None
                if rep is None:
                    spec = self.specs[cs.id]
                    rep = spec.report(self.built[cs.id], q[self.scene.robot_index(spec.robots[0])], d.kins)
                states.append(self._constraint_state(cs, rep))
            return dataclasses.replace(d.snapshot, constraints=tuple(states))

    def _snapshot(self, constraints: tuple[ConstraintState, ...]) -> Snapshot:
        robots = tuple(self._robot_state(i) for i in range(len(self.robots)))
        masters = tuple(m.state(self.robots[m.robot].name, self.targets[m.robot].r_d) for m in self.masters.values())
        res, p = self.last, self.params
        solver = SolverState(self.qp.solver, res.ok if res else True, res.status if res else "not stepped yet",
                             res.solve_time if res else 0.0, self.failed_solves)
        params = Params(p.alpha, p.beta, p.eta, p.eta_d, p.dt, self.impedance.eta_f, self.impedance.eta_V)
        cam = self.scene.camera
        camera = None if cam is None else CameraState(_tuple(self.camera[0]), _tuple(self.camera[1]), cam.fov,
                                                     cam.aspect)
        return Snapshot(self.scene.id, self.t, self.steps, robots, masters, constraints, solver, params,
                        self.operator_present, camera)

    def _robot_state(self, i: int) -> RobotState:
        r, k, tgt, q = self.robots[i], self.kins[i], self.targets[i], self.q[i]
        err = k.tip.t - tgt.t_d
        ang = 2.0 * math.acos(min(1.0, abs(float(k.rotation.r @ tgt.r_d))))
        return RobotState(r.name, _tuple(q), Pose(_tuple(k.tip.t), _tuple(k.rotation.r)), _tuple(k.shaft.a.t),
                          _tuple(k.shaft.b.t), Pose(_tuple(tgt.t_d), _tuple(tgt.r_d)), _tuple(err),
                          math.sqrt(float(err @ err)), ang, float(np.min(np.minimum(q - r.q_min, r.q_max - q))))

    def _constraint_state(self, cs, rep=None) -> ConstraintState:
        """Constraint ``cs``'s state, from its report ``rep`` (measured now when None)."""
        cs = self.specs[cs.id]
        if rep is None:
            rep = cs.report(self.built[cs.id], self.q[self.scene.robot_index(cs.robots[0])], self.kins)
        d = rep.distance if math.isfinite(rep.distance) else None
        return ConstraintState(cs.id, cs.kind, self.enabled[cs.id], d, rep.safe_distance, rep.violation, rep.detail,
                               cs.geometry(self.scene.world))

    # ------------------------------------------------------------------ every period
    @property
    def period_layout(self) -> PeriodLayout:
        """Where each value of ``period_row`` sits (fixed for the session)."""
        if self._period is None:
            self._period = PeriodLayout.for_scene(self.scene, self.robots)
        return self._period

    def period_row(self, out: np.ndarray) -> None:
        """Write this period's state into ``out`` (``period_layout.size`` floats; see ``period``).
        Constraint distances are those this period's QP measured, at the q the period started from."""
        res, p = self.last, self.params
        parts = [np.array((self.t, self.steps, 1.0 if res is None or res.ok else 0.0, res.solve_time if res else 0.0,
                           self.failed_solves, _solver_index(self.qp.solver), p.alpha, p.beta, p.eta, p.eta_d,
                           self.impedance.eta_f, self.impedance.eta_V, 1.0 if self.operator_present else 0.0,
                           self.commands))]
        for i, (q, k, tgt) in enumerate(zip(self.q, self.kins, self.targets)):  # period.ROBOT_FIELDS
            parts += (q, res.q_dot[i] if res is not None else np.zeros(q.shape), k.block[lay_T], k.block[lay_R],
                      tgt.t_d, tgt.r_d)
        for m in self.masters.values():  # period.MASTER_FIELDS
            parts += (m.position, m.wxyz, m.force, (1.0 if m.clutch else 0.0, m.stamp,
                                                    float(FOLLOW_STATES.index(m.follow.state)), m.jaw_command, m.jaw,
                                                    float(m.poses)))
        parts.append(np.array(self._period_constraints(res)))
        np.concatenate(parts, out=out)

    def _period_constraints(self, res) -> list[float]:
        """(enabled, distance, safe distance, violation, active) of every constraint
        (period.CONSTRAINT_FIELDS): from the step's rows (joint limits: the smallest margin, active
        at a limit); NaN distance when it has no rows; active when one of its rows binds."""
        out: list[float] = []
        D = res.D.tolist() if res is not None else []
        binding = self.qp.active_rows().tolist() if res is not None and res.ok else []
        for cs, built, k in self._period_plan():
            out.append(1.0 if self.enabled[cs.id] else 0.0)
            if k is None:  # joint limits of robot i
                margin = built.margin(self.q[self.scene.robot_index(cs.robots[0])])
                out += (margin, 0.0, max(0.0, -margin), 1.0 if self.enabled[cs.id] and margin <= 0.0 else 0.0)
                continue
            span = res.spans[k] if res is not None else None
            if span is None or not span.enabled or span.rows == 0:
                out += (math.nan, built.d_safe, 0.0, 0.0)
                continue
            worst_v, worst_d = -math.inf, math.nan
            for Dr in D[span.start:span.start + span.rows]:
                d = math.sqrt(max(Dr, 0.0)) if span.squared else Dr
                v = -span.sign * (span.d_safe - d)
                if v > worst_v:
                    worst_v, worst_d = v, d
            active = any(binding[span.start:span.start + span.rows])
            out += (worst_d, span.d_safe, max(worst_v, 0.0), 1.0 if active else 0.0)
        return out

    def _period_plan(self) -> list[tuple]:
        """Per constraint of the scene: (spec, controller object, index of its span in a step's
        ``spans``, or None for joint limits)."""
        if self._plan is None:
            index = {c.id: k for k, c in enumerate(self.constraints)}
            self._plan = [(cs, self.built[cs.id], index.get(cs.id)) for cs in self.scene.constraints]
        return self._plan

    # ------------------------------------------------------------------ checkpoint and log
    def checkpoint(self) -> dict:
        """Everything ``step`` depends on, as JSON-exact data (floats round-trip through repr)."""
        with self.lock:
            masters = {n: m.dump() for n, m in self.masters.items()}
            return {
                "t": self.t, "steps": self.steps, "failed_solves": self.failed_solves,
                "q": [q.tolist() for q in self.q],
                "targets": [[list(map(float, tg.t_d)), list(map(float, tg.r_d))] for tg in self.targets],
                "params": {k: getattr(self.params, k) for k in ("alpha", "beta", "eta", "eta_d")},
                "impedance": [self.impedance.eta_f, self.impedance.eta_V],
                "solver": self.qp.solver, "enabled": dict(self.enabled),
                "geometry": {cid: cs.geometry(self.scene.world) for cid, cs in self.specs.items()},
                "prediction": self.qp.prediction_state(), "masters": masters,
                "operator_present": self.operator_present,
            }

    def restore(self, st: dict) -> None:
        """Put this session (built from the same scene) into the state of ``checkpoint``."""
        with self.lock:
            self.t, self.steps, self.failed_solves = st["t"], st["steps"], st["failed_solves"]
            self.q = [np.array(q) for q in st["q"]]
            self.kins = [r.kinematics(q) for r, q in zip(self.robots, self.q)]
            self.targets = [Target(np.array(a), np.array(b)) for a, b in st["targets"]]
            self._set_qp_params(**st["params"])
            self.impedance = CartesianImpedance(*st["impedance"])
            if st["solver"] != self.qp.solver:
                self.qp.set_solver(st["solver"])
            for cid, on in st["enabled"].items():
                self._constraint(cmd.SetConstraintEnabled(cid, on))
            for cid, values in st.get("geometry", {}).items():
                if values:
                    self._geometry(cmd.SetConstraintGeometry(cid, values))
            self.qp.set_prediction_state(st["prediction"])
            self.operator_present = st.get("operator_present", self.operator_present)
            self._camera_pose()
            for n, ms in st["masters"].items():
                self.masters[n].load(ms)

    def start_log(self) -> dict:
        """Log every command from now on; returns the checkpoint the log starts from."""
        with self.lock:
            self._log = []
            return self.checkpoint()

    def log(self) -> list[dict] | None:
        """The commands applied since ``start_log`` (None when not logging)."""
        with self.lock:
            return None if self._log is None else [dict(e) for e in self._log]

    def take_log(self) -> list[dict] | None:
        """The commands applied since ``start_log`` or the last take, and log on (None when not
        logging): a recording collects its log piece by piece."""
        with self.lock:
            if self._log is None:
                return None
            out, self._log = self._log, []
            return out

    def stop_log(self) -> list[dict] | None:
        """The commands not taken yet; logging stops (None when it was not logging)."""
        with self.lock:
            out, self._log = self._log, None
            return out

    def _log_event(self, command: cmd.Command) -> None:
        last = self._log[-1] if self._log else None
        if isinstance(command, cmd.Step) and last is not None and last["op"] == "step":
            last["n"] += command.n  # consecutive steps: one event
        else:
            self._log.append({"step": self.steps, **command.to_json()})



lay_T, lay_R = slice(lay.T, lay.T + 3), slice(lay.R, lay.R + 4)


@lru_cache(maxsize=32)
def _solver_index(name: str) -> float:
    """The solver's index in ``available_solvers`` (a number in the period row)."""
    solvers = available_solvers()
    return float(solvers.index(name)) if name in solvers else -1.0
