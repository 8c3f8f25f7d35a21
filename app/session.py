"""Session: one scene's simulated teleoperation, stepped deterministically.

A Session owns the robots' q, the masters' poses and clutches, the parameters,
the constraints and time. ``step()`` advances one control period:

    master pose -> mapping (registration, motion scale, clutch) -> desired tool poses
    q -> kinematics -> Problem (6) -> q_dot -> q += q_dot dt
    impedance, eq. (7) -> force per master

The same scene, inputs and number of steps give the same q bit for bit. Every
public method takes the session's lock, so a control thread and API or GUI
threads can share one session; a mutator validates all of its input before it
changes anything, so a rejected call leaves the session as it was.
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from controller import (
    CartesianImpedance,
    Cuboid,
    JointLimits,
    LineToPoint,
    MasterSlaveMapping,
    PointToPlane,
    QPParameters,
    ShaftToShaft,
    Target,
    TeleopQP,
    TipToTip,
    normalize_quaternion,
)
from controller.dq import rotation_matrix
from controller.solvers import available_solvers

from .scene import Scene, SceneError, load_scene

MASTER_VELOCITY_TIME_CONSTANT = 0.02
"""s: low-pass filter on the master velocity used by the viscosity term of eq. (7)
(the browser sends poses at <= 20 Hz; a raw difference would spike)."""

MAX_STEPS_PER_CALL = 20_000  # ~6 s of compute at ~0.3 ms a step


class InputError(ValueError):
    """Bad input to a session: the message names the field and what is allowed."""


def _vec(value: Any, n: int, field: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{field}: expected {n} numbers, got {value!r}") from None
    if a.shape != (n,):
        raise InputError(f"{field}: expected {n} numbers, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{field}: every value must be finite (no NaN or infinity), got {a.tolist()}")
    return a


def _quat(value: Any, field: str) -> np.ndarray:
    a = _vec(value, 4, field)
    try:
        return normalize_quaternion(a)
    except ValueError:
        raise InputError(f"{field}: a rotation [w, x, y, z] must have a non-zero norm, got {a.tolist()}") from None


@dataclass
class Master:
    name: str
    robot: int
    mapping: MasterSlaveMapping
    position: np.ndarray
    wxyz: np.ndarray
    velocity: np.ndarray
    force: np.ndarray
    prev_position: np.ndarray


PARAM_RANGES = {
    "alpha": (0.0, 1.0, "in [0, 1]"),
    "beta": (0.0, 1.0, "in [0, 1]"),
    "eta": (1e-9, 1e4, "in (0, 10000] 1/s"),
    "eta_d": (1e-9, None, "> 0 1/s with eta_d * dt < 1"),
    "motion_scale": (1e-3, 10.0, "in [0.001, 10]"),
    "eta_f": (0.0, 1e4, "in [0, 10000] N/m"),
    "eta_V": (0.0, 1e3, "in [0, 1000] N s/m"),
}


class Capture(NamedTuple):
    t: float
    steps: int
    q: list
    kins: list
    targets: list
    last: Any
    failed_solves: int
    masters: tuple  # (name, robot index, position, wxyz, clutched, motion scale, force)
    enabled: dict
    solver: str
    params: tuple  # alpha, beta, eta, eta_d, dt
    impedance: CartesianImpedance


class Session:
    """One scene, simulated. Build with ``Session(scene)`` or ``Session.from_id(id)``."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.lock = threading.RLock()
        self._recording: list[dict] | None = None
        self._build()

    @classmethod
    def from_id(cls, scene_id: str) -> Session:
        return cls(load_scene(scene_id))

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        from robots import MODELS

        sc = self.scene
        self.robots = []
        for i, spec in enumerate(sc.robots):
            robot = MODELS[spec.model](name=spec.name)
            robot.set_base(spec.base.position, spec.base.wxyz)
            if spec.q_home is not None:
                q = np.asarray(spec.q_home, dtype=float)
                if q.shape != (robot.n,):
                    raise SceneError(f"{sc.id}: robots[{i}].q_home: expected {robot.n} values "
                                     f"({', '.join(robot.joint_names)}), got {q.size}")
                bad = np.flatnonzero((q < robot.q_min) | (q > robot.q_max))
                if bad.size:
                    j = int(bad[0])
                    raise SceneError(f"{sc.id}: robots[{i}].q_home[{j}] ({robot.joint_names[j]}) = {q[j]} is outside "
                                     f"its limits [{robot.q_min[j]}, {robot.q_max[j]}]")
                robot.q_home_scene = q
            else:
                robot.q_home_scene = np.array(robot.q_home, dtype=float)
            self.robots.append(robot)
        c = sc.controller
        self.params = QPParameters(alpha=c.alpha, beta=c.beta, eta=c.eta, eta_d=c.eta_d, dt=c.dt)
        self.Lambda_R, self.Lambda_F = c.Lambda_R, c.Lambda_F
        self.constraint_kinds: dict[str, str] = {}
        self._enabled = {cs.id: cs.enabled for cs in sc.constraints}
        self.constraints = []
        self.joint_limits: dict[str, tuple[int, JointLimits]] = {}
        for cs in sc.constraints:
            self.constraint_kinds[cs.id] = cs.kind
            built = self._build_constraint(cs)
            if isinstance(built, tuple):
                self.joint_limits[cs.id] = built
            else:
                self.constraints.append(built)
        self.qp = TeleopQP(
            [r.n for r in self.robots],
            [self._lambda(r) for r in self.robots],
            self._limits(),
            self.constraints,
            self.params,
            solver=c.solver,
            discretization=c.discretization,
        )
        self.impedance = CartesianImpedance(sc.impedance.eta_f, sc.impedance.eta_V)
        self.reset()

    def _lambda(self, robot) -> np.ndarray:
        return np.where(robot.forceps_mask, self.Lambda_F, self.Lambda_R).astype(float)

    def _limits(self) -> list[JointLimits | None]:
        out: list[JointLimits | None] = [None] * len(self.robots)
        for cid, (i, lim) in self.joint_limits.items():
            out[i] = lim if self._enabled.get(cid, True) else None
        return out

    def _build_constraint(self, cs):
        sc, w = self.scene, self.scene.world
        idx = [sc.robot_index(r) for r in cs.robots]
        if cs.kind == "shaft-shaft":
            segments = tuple(cs.segments or ("shaft", "shaft"))
            for i, seg in zip(idx, segments):
                r = self.robots[i]
                if seg == "wrist" and r.wrist_length(r.q_home_scene) < 1e-3:
                    raise SceneError(f"{sc.id}: constraint {cs.id!r}: robot {r.name!r} has no wrist beyond its shaft "
                                     f"(its shaft ends at the tool tip); use segments 'shaft' for it")
            return ShaftToShaft(cs.id, idx[0], idx[1], cs.d_safe, enabled=cs.enabled, segments=segments)
        if cs.kind == "tip-tip":
            return TipToTip(cs.id, idx[0], idx[1], cs.d_safe, enabled=cs.enabled)
        if cs.kind == "tip-plane":
            if cs.plane == "board" and cs.plane not in w.planes:
                top = w.board.center[2] + 0.5 * w.board.size[2]
                n, p = np.array([0.0, 0.0, 1.0]), np.array([w.board.center[0], w.board.center[1], top])
            else:
                n, p = np.asarray(w.planes[cs.plane].normal, float), np.asarray(w.planes[cs.plane].point, float)
            n = n / np.linalg.norm(n)
            return PointToPlane(cs.id, idx[0], n, float(n @ p), cs.d_safe, cs.zone or "restricted", cs.enabled)
        if cs.kind == "entry-sphere":
            return LineToPoint(cs.id, idx[0], np.asarray(w.entry_points[cs.entry_point], float), cs.d_safe,
                               cs.zone or "safe", cs.enabled)
        if cs.kind == "workspace-cuboid":
            b = w.boxes[cs.box]
            return Cuboid(cs.id, idx[0], b.center, b.half_extents, rotation_matrix(np.asarray(b.wxyz)),
                          cs.d_safe, cs.enabled)
        r = self.robots[idx[0]]
        return idx[0], JointLimits(r.q_min, r.q_max, r.qd_max, self.scene.controller.joint_limit_gain)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the scene's start: home configurations, masters at their start poses."""
        with self.lock:
            sc = self.scene
            self.t = 0.0
            self.steps = 0
            self.failed_solves = 0
            self.q = [r.q_home_scene.copy() for r in self.robots]
            self._enabled = {cs.id: cs.enabled for cs in sc.constraints}
            for c in self.constraints:
                c.enabled = self._enabled[c.id]
            self.qp.limits = self._limits()
            self.params.alpha, self.params.beta = sc.controller.alpha, sc.controller.beta
            self.params.eta, self.params.eta_d = sc.controller.eta, sc.controller.eta_d
            self.impedance = CartesianImpedance(sc.impedance.eta_f, sc.impedance.eta_V)
            if self.qp.solver != sc.controller.solver:
                self.qp.set_solver(sc.controller.solver)
            self.qp.reset()
            self.kins = [r.kinematics(q) for r, q in zip(self.robots, self.q)]
            self.masters: dict[str, Master] = {}
            for ms in sc.masters:
                i = sc.robot_index(ms.robot)
                mapping = MasterSlaveMapping(ms.motion_scale, ms.registration_wxyz)
                p, r = np.array(ms.start.position), np.array(ms.start.wxyz)
                mapping.engage(p, r, self.kins[i].tip.t, self.kins[i].rotation.r)
                self.masters[ms.name] = Master(ms.name, i, mapping, p, r, np.zeros(3), np.zeros(3), p.copy())
            # robots without a master hold their start pose
            self.targets = [Target(k.tip.t.copy(), k.rotation.r.copy()) for k in self.kins]
            self.last = None
            self._record({"op": "reset"})

    # ------------------------------------------------------------------ inputs
    def _master(self, name: str) -> Master:
        if name not in self.masters:
            raise InputError(f"unknown master {name!r}; masters: {', '.join(self.masters) or '(none)'}")
        return self.masters[name]

    def set_master_pose(self, name: str, position: Any, wxyz: Any) -> None:
        """The master handle's pose (m, unit quaternion wxyz; a non-unit one is normalised)."""
        with self.lock:
            m = self._master(name)
            p = _vec(position, 3, "position")
            raw = _vec(wxyz, 4, "wxyz")
            r = _quat(raw, "wxyz")
            m.position, m.wxyz = p, r
            # the raw input: replay normalises it the same way, bit for bit
            self._record({"op": "pose", "name": name, "position": p.tolist(), "wxyz": raw.tolist()})

    def set_clutch(self, name: str, engaged: bool) -> None:
        """Press (True) or release (False) the clutch of a master."""
        with self.lock:
            m = self._master(name)
            if not isinstance(engaged, bool):
                raise InputError(f"engaged: expected true or false, got {engaged!r}")
            m.mapping.set_clutch(engaged, m.position, m.wxyz)
            self._record({"op": "clutch", "name": name, "engaged": engaged})

    def set_params(self, **values: Any) -> None:
        """Change any of beta, alpha, eta, eta_d, motion_scale, eta_f, eta_V, solver: all or nothing."""
        with self.lock:
            allowed = set(PARAM_RANGES) | {"solver"}
            unknown = sorted(set(values) - allowed)
            if unknown:
                raise InputError(f"unknown parameter(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
            clean: dict[str, Any] = {}
            for key, v in values.items():
                if key == "solver":
                    if v not in available_solvers():
                        raise InputError(f"solver: unknown {v!r}; allowed: {', '.join(available_solvers())}")
                    clean[key] = v
                    continue
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise InputError(f"{key}: expected a finite number, got {v!r}")
                lo, hi, text = PARAM_RANGES[key]
                if v < lo or (hi is not None and v > hi) or (key == "eta_d" and v * self.params.dt >= 1.0):
                    raise InputError(f"{key}: must be {text}, got {v!r}")
                clean[key] = float(v)
            for key, v in clean.items():
                if key == "solver":
                    self.qp.set_solver(v)
                elif key == "motion_scale":
                    for m in self.masters.values():
                        m.mapping.set_motion_scale(v)
                elif key in ("eta_f", "eta_V"):
                    self.impedance = self.impedance._replace(**{key: v})
                else:
                    setattr(self.params, key, v)
            self._record({"op": "params", "values": clean})

    def set_constraint_enabled(self, cid: str, enabled: bool) -> None:
        with self.lock:
            if cid not in self.constraint_kinds:
                raise InputError(f"unknown constraint {cid!r}; constraints: {', '.join(self.constraint_kinds)}")
            if not isinstance(enabled, bool):
                raise InputError(f"enabled: expected true or false, got {enabled!r}")
            self._enabled[cid] = enabled
            for c in self.constraints:
                if c.id == cid:
                    c.enabled = enabled
            self.qp.limits = self._limits()
            self._record({"op": "constraint", "id": cid, "enabled": enabled})

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        """Advance n control periods."""
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_STEPS_PER_CALL:
            raise InputError(f"steps: expected a whole number in [1, {MAX_STEPS_PER_CALL}], got {n!r}")
        with self.lock:
            self._record({"op": "step", "n": n})
            for _ in range(n):
                self._step_once()

    def _step_once(self) -> None:
        dt = self.params.dt
        for m in self.masters.values():
            t_d, r_d = m.mapping.desired(m.position, m.wxyz)
            self.targets[m.robot] = Target(t_d, r_d)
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
            tgt = self.targets[m.robot]
            t = self.kins[m.robot].block[:3]  # tip position (controller.layout): no views built per step
            m.force = self.impedance.master_force(m.mapping, t, tgt.t_d, m.velocity)
        self.last = res
        self.t = (self.steps + 1) * dt
        self.steps += 1

    # ------------------------------------------------------------------ output
    def capture(self) -> Capture:
        """References to the current state, cheap enough for every control period: the
        arrays it holds are never changed in place, so ``snapshot_of`` may build the JSON
        from it later in another thread without the lock."""
        with self.lock:
            return Capture(
                self.t, self.steps, self.q, self.kins, list(self.targets), self.last, self.failed_solves,
                tuple((m.name, m.robot, m.position, m.wxyz, m.mapping.clutched, m.mapping.motion_scale, m.force)
                      for m in self.masters.values()),
                dict(self._enabled), self.qp.solver,
                (self.params.alpha, self.params.beta, self.params.eta, self.params.eta_d, self.params.dt),
                self.impedance,
            )

    def snapshot(self) -> dict:
        """The state as plain JSON-ready data (SI units; *_mm fields for people)."""
        return snapshot_of(self, self.capture())

    # ------------------------------------------------------------------ recording
    def _record(self, event: dict) -> None:
        if self._recording is None:
            return
        last = self._recording[-1] if self._recording else None
        if event["op"] == "step" and last is not None and last["op"] == "step":
            last["n"] += event["n"]  # consecutive steps: one event
        else:
            self._recording.append({"step": self.steps, **event})

    def start_recording(self) -> None:
        """Record from now on: a checkpoint of the current state, then every input."""
        from .recording import checkpoint

        with self.lock:
            self._recording = []
            self._checkpoint = checkpoint(self)

    def save_recording(self, path: str | Path) -> None:
        """Write the scene, the checkpoint, every input since start_recording and the final state (JSON)."""
        with self.lock:
            if self._recording is None:
                raise InputError("not recording: call start_recording() first")
            data = {"scene": self.scene.model_dump(), "start": self._checkpoint,
                    "events": self._recording, "final": self.snapshot()}
        Path(path).write_text(json.dumps(data))

    @staticmethod
    def replay(path: str | Path) -> Session:
        """A fresh session at the recording's checkpoint with the recorded inputs applied in
        order: its q equals the recorded session's bit for bit (with a stateless QP backend:
        gi, the default, daqp or quadprog; PIQP keeps solver state between steps)."""
        from .recording import replay

        return replay(path)


def snapshot_of(session: Session, cap: Capture) -> dict:
    """The JSON-ready state of a capture; reads only what never changes after building
    (robots' limits, constraint geometry), so it needs no lock."""
    res = cap.last
    robots = []
    for i, (r, k) in enumerate(zip(session.robots, cap.kins)):
        tgt, q = cap.targets[i], cap.q[i]
        err = k.tip.t - tgt.t_d
        e = math.sqrt(float(err @ err))
        ang = 2.0 * math.acos(min(1.0, abs(float(k.rotation.r @ tgt.r_d))))
        robots.append({
            "name": r.name, "q": q.tolist(),
            "tip": {"position": k.tip.t.tolist(), "wxyz": k.rotation.r.tolist()},
            "shaft": {"a": k.shaft.a.t.tolist(), "b": k.shaft.b.t.tolist()},  # b: tool-tip side
            "desired": {"position": list(map(float, tgt.t_d)), "wxyz": list(map(float, tgt.r_d))},
            "tracking_error": err.tolist(), "tracking_error_m": e, "tracking_error_mm": 1e3 * e,
            "rotation_error_rad": ang,
            "joint_limit_margin": float(np.min(np.minimum(q - r.q_min, r.q_max - q))),
        })
    masters = [{
        "name": name, "robot": session.robots[i].name, "position": p.tolist(), "wxyz": r.tolist(),
        "clutch": clutched, "motion_scale": scale, "force": f.tolist(), "force_n": math.sqrt(float(f @ f)),
    } for name, i, p, r, clutched, scale, f in cap.masters]
    reports = {c.id: c.measure_report(cap.kins) for c in session.constraints}  # this state, enabled or not
    constraints = []
    for cid, kind in session.constraint_kinds.items():
        if cid in reports:
            rep = reports[cid]
            d, ds, v, detail = rep.distance, rep.safe_distance, rep.violation, rep.detail
        else:  # joint limits: distance = smallest margin to a limit
            i, lim = session.joint_limits[cid]
            margin = lim.margin(cap.q[i])
            d, ds, v, detail = margin, 0.0, max(0.0, -margin), "joint"
        finite = math.isfinite(d)
        constraints.append({
            "id": cid, "kind": kind, "enabled": cap.enabled[cid],
            "distance": d if finite else None, "safe_distance": ds, "violation": v,
            "distance_mm": 1e3 * d if finite else None, "safe_distance_mm": 1e3 * ds,
            "violation_mm": 1e3 * v, "detail": detail,
        })
    alpha, beta, eta, eta_d, dt = cap.params
    return {
        "scene": session.scene.id, "time": cap.t, "steps": cap.steps,
        "robots": robots, "masters": masters, "constraints": constraints,
        "solver": {
            "name": cap.solver, "ok": res.ok if res else True,
            "status": res.status if res else "not stepped yet",
            "solve_time": res.solve_time if res else 0.0, "failed_solves": cap.failed_solves,
        },
        "params": {"alpha": alpha, "beta": beta, "eta": eta, "eta_d": eta_d, "dt": dt,
                   "eta_f": cap.impedance.eta_f, "eta_V": cap.impedance.eta_V},
    }
