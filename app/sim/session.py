"""Session: one scene's simulated teleoperation, stepped deterministically.

A Session owns the robots' q, the masters (``masters``: poses, inputs, teleoperation states,
jaws), the operator's presence, the parameters, the constraints, the camera and time.
``step()`` advances one control period:

    camera pose (a camera carried by a robot) -> registration of the camera-registered masters
    operator present, clutch, alignment -> each master's state (controller.follow)
    master pose -> mapping (registration, motion scale, holding, locks) -> desired tool poses
    q -> kinematics -> Problem (6) -> q_dot -> q += q_dot dt
    impedance, eq. (7) -> force per following master; its jaw toward its command at jaw_rate

all in one compiled call on flat arrays (``control_period``; they live in one object with
named accessors, ``arrays``: ``state.PeriodArrays``); a robot a script drives
(``scripted``, ``driving``) takes its desired pose from the script's motion instead of its
master. What it gives out, its period row (``period``) and its snapshot (``readout``), is read
from the same arrays (``output``).

Inputs are ``commands`` (checked against the scene when they are built) given to ``apply``;
the same scene, commands and number of steps give the same q bit for bit. ``apply`` and
``snapshot`` take the session's lock, so a control thread and other threads can share it.
"""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np

from controller import VFI, CartesianImpedance, QPParameters, Target, TeleopQP
from controller import layout as lay
from controller import master_side as ms
from controller.dq import qmul
from controller.qp import PYTHON, StepResult
from robots.kinematics import RobotKinematics

from . import commands as cmd
from .camera import scene_camera_pose
from .checkpoint import Checkpoint, Gains
from .control_period import period
from .driving import Driving
from .masters import Master, build_masters
from .measured import SetMeasuredJoints, apply_measurement
from .methods import CommandMethods
from .output import HEAD, SessionOutput, solver_index
from .period import ScriptedFields, names
from .rig import Rig
from .scene import Scene, load_scene
from .scripted import DRIVERS, OPERATING_STATES, RobotDriver
from .snapshot import as_tuple
from .state import CompiledStep, MasterTable, PeriodArrays

SCRIPTED = ScriptedFields(*range(len(names(ScriptedFields))))
"""Each field's column in ``arrays.scripted`` (the row's order of ``period.ScriptedFields``)."""
STREAMED = (cmd.Step, cmd.SetMasterPose, SetMeasuredJoints)
"""Commands that change no global field of the row (applied at up to 1 kHz: no ``_command_changed``)."""


class Session(Driving, CommandMethods, SessionOutput):
    """One scene, simulated. Build with ``Session(scene)`` or ``Session.from_id(id)``."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.rig = Rig(scene)
        self.robots = self.rig.robots
        self.lock = threading.RLock()
        self.watcher = None  # told of each command applied and period made (a recording: ``app.recording.stepped``)
        self.commands = 0  # commands a control loop has applied (its journal's count; period_row writes it)
        self.built = dict(zip((cs.id for cs in scene.constraints), self.rig.build_constraints()))
        self.constraints = [b for b in self.built.values() if isinstance(b, VFI)]
        c = scene.controller
        self.params = QPParameters(alpha=c.alpha, beta=c.beta, eta=c.eta, eta_d=c.eta_d, dt=c.dt)
        Lambda = [np.where(r.forceps_mask, c.Lambda_F, c.Lambda_R).astype(float) for r in self.robots]
        self.qp = TeleopQP([r.n for r in self.robots], Lambda, [None] * len(self.robots), self.constraints,
                           self.params, solver=c.solver, discretization=c.discretization)
        self._state_arrays()
        self._reset(cmd.Reset())
        self._command_changed()

    def _state_arrays(self) -> None:
        """The state a period reads and writes, as flat arrays in one object (``state``: q, the
        targets, the kinematics blocks, the masters' table, the row's global and scripted
        fields); ``q``, ``targets``, ``kins`` and ``masters`` are read through it."""
        self.arrays = PeriodArrays(self.qp.robot_table, len(self.robots))
        self._compiled = all(r.tree is not None and not r.frame_names for r in self.robots)
        self._trees = tuple(r.tree for r in self.robots) if self._compiled else ()
        self._carried_camera = self.scene.camera is not None and self.scene.camera.robot is not None
        self._output_state()

    @classmethod
    def from_id(cls, scene_id: str) -> Session:
        return cls(load_scene(scene_id))

    # ------------------------------------------------------------------ commands
    def apply(self, command: cmd.Command) -> None:
        """Apply a command built by ``commands`` (checked there against the scene). Only a
        state-dependent refusal can raise: a scripted robot's motion command while it is not ENABLED
        (``scripted``: InputError, and nothing changed)."""
        with self.lock:
            self._HANDLERS[type(command)](self, command)  # a refused command raises InputError: not recorded
            if self.watcher is not None and type(command) is not cmd.Step:
                self.watcher.applied(command)
            if type(command) not in STREAMED:
                self._command_changed()

    def step(self, n: int = 1) -> None:
        """Advance n control periods."""
        self.apply(cmd.advance(n))

    def _reset(self, c: cmd.Reset) -> None:
        sc = self.scene
        self.t, self.steps, self.failed_solves = 0.0, 0, 0
        self.arrays.compiled, self.arrays.result = None, None
        self._kins: list | None = None
        self._forget_row_plan()
        self.q = self.rig.q_home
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
        self.arrays.masters = MasterTable(build_masters(sc, self.rig, self.kins, self._frame_rotation))
        self._build_drivers()
        self.operator_present = not sc.require_operator
        self.targets = [Target(k.tip.t, k.rotation.r) for k in self.kins]  # masterless robots hold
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
            for m in self.arrays.masters.edit().values():
                if m.registration == "camera":
                    m.mapping.set_registration(qmul(self.camera[1], m.r_frame))

    def _refresh(self, m: Master | None = None) -> None:
        """Each master's (or ``m``'s) teleoperation state for the inputs now."""
        for x in ([m] if m is not None else self.arrays.masters.edit().values()):
            x.follow.update(self.operator_present, x.clutch, x.position, x.wxyz, self.targets[x.robot].r_d)

    def _pose(self, c: cmd.SetMasterPose) -> None:
        row = self.arrays.masters.pose_row(c.name)
        if row is not None and (c.clutch is None or c.clutch == bool(row[ms.CLUTCH])):
            row[ms.POS:ms.POS + 3], row[ms.WXYZ:ms.WXYZ + 4] = c.position, c.wxyz  # a device's 1 kHz samples
            row[ms.POSES] += 1.0
            if c.t is not None:
                row[ms.STAMP] = c.t
            if c.jaw is not None:
                row[ms.JAW_CMD] = c.jaw
            return
        m = self.arrays.masters.edit()[c.name]
        m.position, m.wxyz = np.array(c.position), np.array(c.wxyz)
        m.poses += 1
        if c.t is not None:
            m.stamp = c.t
        if c.jaw is not None:
            m.jaw_command = c.jaw
        if c.clutch is not None and c.clutch != m.clutch:
            self._clutch(cmd.SetClutch(c.name, c.clutch))

    def _clutch(self, c: cmd.SetClutch) -> None:
        m = self.arrays.masters.edit()[c.name]
        m.clutch = c.engaged
        self._refresh(m)

    def _jaw(self, c: cmd.SetJaw) -> None:
        self.arrays.masters.edit()[c.name].jaw_command = c.angle

    def _operator(self, c: cmd.SetOperatorPresent) -> None:
        self.operator_present = c.present
        self._refresh()

    def _locks(self, c: cmd.SetLocks) -> None:
        m = self.arrays.masters.edit()[c.name]
        t, r = m.mapping.locks
        m.follow.set_locks(t if c.translation is None else c.translation, r if c.rotation is None else c.rotation)
        self._refresh(m)

    def _alignment(self, c: cmd.SetAlignment) -> None:
        m = self.arrays.masters.edit()[c.name]
        f = m.follow
        f.set_alignment(c.mode or f.alignment, f.tolerance if c.tolerance is None else c.tolerance)
        self._refresh(m)

    def _registration(self, c: cmd.SetRegistration) -> None:
        m = self.arrays.masters.edit()[c.name]
        m.registration = c.frame
        m.mapping.set_registration(qmul(self._frame_rotation(c.frame), m.r_frame))

    def _params(self, c: cmd.SetParams) -> None:
        for key, v in c.values.items():
            if key == "solver":
                self.qp.set_solver(v)
            elif key == "motion_scale":
                for m in self.arrays.masters.edit().values():
                    m.mapping.set_motion_scale(v)
            elif key in ("eta_f", "eta_V"):
                self.impedance = self.impedance._replace(**{key: v})
            else:
                self._set_qp_params(**{key: v})

    def _set_qp_params(self, **values: float) -> None:
        self.params = self.qp.params = dataclasses.replace(self.params, **values)

    def _constraint(self, c: cmd.SetConstraintEnabled) -> None:
        self._forget_row_plan()
        self.enabled[c.id] = c.enabled
        built = self.built[c.id]
        if isinstance(built, VFI):
            built.enabled = c.enabled
        self._set_limits()

    def _geometry(self, c: cmd.SetConstraintGeometry) -> None:
        self._forget_row_plan()
        spec = self.specs[c.id].edited(self.scene.world, c.values)
        spec.update(self.built[c.id], self.scene.world)
        self.specs[c.id] = spec

    def _set_limits(self) -> None:
        limits = [None] * len(self.robots)
        for cs in self.scene.constraints:
            if cs.JOINT_SPACE and self.enabled[cs.id]:
                limits[self.scene.robot_index(cs.robots[0])] = self.built[cs.id]
        self.qp.limits = limits

    def _steps(self, c: cmd.Step) -> None:
        for _ in range(c.n):
            self._step_once()
            if self.watcher is not None:
                self.watcher.stepped()

    _HANDLERS = {cmd.Reset: _reset, cmd.SetMasterPose: _pose, cmd.SetClutch: _clutch, cmd.SetParams: _params,
                 cmd.SetConstraintEnabled: _constraint, cmd.SetConstraintGeometry: _geometry, cmd.Step: _steps,
                 cmd.SetJaw: _jaw, cmd.SetOperatorPresent: _operator, cmd.SetLocks: _locks,
                 cmd.SetAlignment: _alignment, cmd.SetRegistration: _registration, SetMeasuredJoints: apply_measurement,
                 **Driving._DRIVING_HANDLERS}

    # ------------------------------------------------------------------ one control period
    def _step_once(self) -> None:
        if self._carried_camera and self.camera is not None:
            self._follow_camera()
        scripted = any(d.busy for d in self.drivers)
        if scripted:
            self._scripted_period()
        a, M = self.arrays, self.arrays.masters.current_table()
        if self._compiled and self.qp.compiled_backend() != PYTHON:
            pre = self.qp.prepare()
            out = np.empty(self.qp.out_size(pre))
            t0 = time.perf_counter()
            finite, code = period(M, a.targets, a.q, a.blocks, self._trees, a.tips, self.qp.robot_table, out,
                                  pre.buf, pre.structs, pre.gains, pre.joints, pre.kinds, pre.rows, pre.settings,
                                  pre.predict, pre.remember, pre.backend, self.operator_present, self.scene.jaw_rate,
                                  self.impedance.eta_f, self.impedance.eta_V)
            a.compiled, a.result = CompiledStep(out, pre, finite, code, time.perf_counter() - t0), None
            self._kins = None
            ok = self.qp.solved(pre, finite, code)
        else:
            ok = self._step_python(M)
        a.masters.stepped()  # the table has this period's master side
        if not ok:
            self.failed_solves += 1
        if scripted or not ok:
            self._scripted_after(ok, self.last.status)
            self._scripted_row()
        self.steps += 1
        self.t = self.steps * self.params.dt

    def _step_python(self, M: np.ndarray) -> bool:
        """The period with ``TeleopQP.step`` (a solver called from Python) and ``Robot.kinematics``
        (robots the compiled kinematics does not cover) around the same master-side kernels."""
        dt, a = self.params.dt, self.arrays
        ms.update_states(M, a.targets, self.operator_present)
        ms.desired_poses(M, a.targets, self.scene.jaw_rate, dt)
        joints = [a.joints(i) for i in range(len(self.robots))]
        res = self.qp.step(joints, self.kins, [a.target(i) for i in range(len(self.robots))])
        a.compiled, a.result = None, res
        self.q = res.q_next  # q + dt q_dot (q when the step failed)
        self.kins = [r.kinematics(q) for r, q in zip(self.robots, joints)]
        ms.master_forces(M, a.targets, a.tips, dt, self.impedance.eta_f, self.impedance.eta_V)
        return res.ok

    # ------------------------------------------------------------------ the state, read through the arrays
    @property
    def q(self) -> list[np.ndarray]:
        """Each robot's joint positions now (copies)."""
        return [self.arrays.joints(i).copy() for i in range(len(self.robots))]

    @q.setter
    def q(self, values) -> None:
        for i, x in enumerate(values):
            self.arrays.joints(i)[:] = x

    @property
    def kins(self) -> list:
        """Each robot's kinematics at q now (``RobotKinematics``, their own arrays)."""
        if self._kins is None:
            a = self.arrays
            self._kins = [RobotKinematics(a.joints(i).copy(), a.block(i).copy()) for i in range(len(self.robots))]
        return self._kins

    @kins.setter
    def kins(self, kins) -> None:
        self._kins = list(kins)
        for i, (tip, k) in enumerate(zip(self.arrays.tips, self._kins)):
            v = self.arrays.block(i)
            v[:] = lay.pack(k)
            tip[:] = v[lay.TIP_T:lay.TIP_T + 3]

    @property
    def targets(self) -> list[Target]:
        """Each robot's desired tool pose (t_d, r_d) now (copies)."""
        return [Target(t.copy(), r.copy()) for t, r in (self.arrays.target(i) for i in range(len(self.robots)))]

    @targets.setter
    def targets(self, targets) -> None:
        for i, (t_d, r_d) in enumerate(targets):
            self.arrays.set_target(i, t_d, r_d)

    @property
    def masters(self) -> dict[str, Master]:
        """The masters, up to date with the last period: to read. Commands change them (the
        handlers take them with ``arrays.masters.edit()``)."""
        return self.arrays.masters.read()

    @property
    def last(self) -> StepResult | None:
        """The last step's result (None before the first step; made from a compiled step once)."""
        a = self.arrays
        if a.result is None and a.compiled is not None:
            a.result = self.qp.result(*a.compiled)
        return a.result

    @property
    def solved(self) -> bool:
        """Did the last step solve (True before the first)?"""
        c = self.arrays.compiled
        if c is not None:
            return self.qp.solved(c.prepared, c.finite, c.code)
        return self.arrays.result is None or self.arrays.result.ok

    @property
    def solve_time(self) -> float:
        """s: the last step's compiled call (0 before the first step)."""
        a = self.arrays
        if a.compiled is not None:
            return a.compiled.solve_time
        return a.result.solve_time if a.result is not None else 0.0

    def _command_changed(self) -> None:
        """After a command: the row's global fields again, and its constraint plan."""
        h, p = self.arrays.head, self.params
        h[HEAD.solver] = solver_index(self.qp.solver)
        h[HEAD.alpha], h[HEAD.beta], h[HEAD.eta], h[HEAD.eta_d] = p.alpha, p.beta, p.eta, p.eta_d
        h[HEAD.eta_f], h[HEAD.eta_V] = self.impedance.eta_f, self.impedance.eta_V
        h[HEAD.operator_present] = 1.0 if self.operator_present else 0.0
        self._scripted_row()

    def _scripted_row(self) -> None:
        """Each robot's operating state, busy, homed and commanded, for the period row."""
        c = SCRIPTED
        for row, d in zip(self.arrays.scripted, self.drivers):
            row[c.operating_state], row[c.busy] = OPERATING_STATES.index(d.state), d.busy
            row[c.homed], row[c.commanded] = d.homed, DRIVERS.index(d.driver)

    # ------------------------------------------------------------------ checkpoint
    def checkpoint(self) -> Checkpoint:
        """Everything ``step`` depends on (``checkpoint.Checkpoint``: JSON-exact, floats round-trip)."""
        with self.lock:
            masters = {n: m.dump() for n, m in self.masters.items()}
            return Checkpoint(
                t=self.t, steps=self.steps, failed_solves=self.failed_solves, q=tuple(as_tuple(q) for q in self.q),
                targets=tuple((as_tuple(tg.t_d), as_tuple(tg.r_d)) for tg in self.targets),
                params=Gains(self.params.alpha, self.params.beta, self.params.eta, self.params.eta_d),
                impedance=(self.impedance.eta_f, self.impedance.eta_V), solver=self.qp.solver,
                enabled=dict(self.enabled),
                geometry={cid: cs.geometry(self.scene.world) for cid, cs in self.specs.items()},
                prediction=self.qp.prediction_state(), masters=masters, operator_present=self.operator_present,
                drivers=tuple(d.dump() for d in self.drivers))

    def restore(self, cp: Checkpoint) -> None:
        """Put this session (built from the same scene) into the state of ``checkpoint``; a
        field an old checkpoint lacks (None) keeps this session's value."""
        with self.lock:
            self.t, self.steps, self.failed_solves = cp.t, cp.steps, cp.failed_solves
            self.q = [np.array(q) for q in cp.q]
            self.kins = [r.kinematics(q) for r, q in zip(self.robots, self.q)]
            self.targets = [Target(np.array(a), np.array(b)) for a, b in cp.targets]
            self._set_qp_params(**cp.params._asdict())
            self.impedance = CartesianImpedance(*cp.impedance)
            if cp.solver != self.qp.solver:
                self.qp.set_solver(cp.solver)
            for cid, on in cp.enabled.items():
                self._constraint(cmd.SetConstraintEnabled(cid, on))
            for cid, values in cp.geometry.items():
                if values:
                    self._geometry(cmd.SetConstraintGeometry(cid, values))
            self.qp.set_prediction_state(cp.prediction)
            if cp.operator_present is not None:
                self.operator_present = cp.operator_present
            self._camera_pose()
            for n, m in cp.masters.items():
                self.arrays.masters.edit()[n].load(m)
            if cp.drivers is not None:
                self.drivers = [RobotDriver.load(d) for d in cp.drivers]
            self._command_changed()
