"""The state of a session at one instant, as immutable typed values (SI units).

Built by ``Session.snapshot`` and published by the control loops to their readers (console,
API, benches) in this form; ``to_json`` turns it into the API's JSON, with the ``*_mm`` fields
for people, at the edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

Vec = tuple[float, ...]


def as_tuple(a) -> tuple[float, ...]:
    """An array or sequence of numbers as a tuple of floats (what the frozen values hold)."""
    return tuple(a.tolist()) if hasattr(a, "tolist") else tuple(map(float, a))


def _mm(x: float | None) -> float | None:
    return None if x is None else 1e3 * x


@dataclass(frozen=True)
class Pose:
    position: Vec  # m
    wxyz: Vec  # unit quaternion

    def to_json(self) -> dict:
        return {"position": list(self.position), "wxyz": list(self.wxyz)}


@dataclass(frozen=True)
class RobotState:
    name: str
    q: Vec  # rad or m, QP joint order
    tip: Pose  # tool tip
    shaft_a: Vec  # shaft ends (m); b is on the tool-tip side
    shaft_b: Vec
    desired: Pose  # the desired tool pose of Problem (6)
    tracking_error: Vec  # t - t_d (m)
    tracking_error_m: float  # ||t - t_d||
    rotation_error_rad: float  # angle between r and r_d
    joint_limit_margin: float  # smallest distance of q to a position limit (rad or m; < 0 outside)
    operating_state: str = "ENABLED"  # CRTK: DISABLED, ENABLED, PAUSED, FAULT (sim.scripted)
    homed: bool = True
    busy: bool = False  # a move (or jaw move) is under way
    driver: str = "master"  # what drives it: its master, or a script's commands

    def to_json(self) -> dict:
        return {"name": self.name, "q": list(self.q), "tip": self.tip.to_json(),
                "shaft": {"a": list(self.shaft_a), "b": list(self.shaft_b)}, "desired": self.desired.to_json(),
                "tracking_error": list(self.tracking_error), "tracking_error_m": self.tracking_error_m,
                "tracking_error_mm": 1e3 * self.tracking_error_m, "rotation_error_rad": self.rotation_error_rad,
                "joint_limit_margin": self.joint_limit_margin, "operating_state": self.operating_state,
                "homed": self.homed, "busy": self.busy, "driver": self.driver}


MASTER_INPUTS = ("name", "position", "wxyz", "clutch", "motion_scale", "jaw_command", "alignment",
                 "alignment_tolerance", "translation_locked", "rotation_locked", "registration", "poses")
"""The fields of a master's state that only its operator's commands change."""


@dataclass(frozen=True)
class MasterState:
    name: str
    robot: str  # the robot it drives
    position: Vec  # m, master coordinates
    wxyz: Vec
    clutch: bool  # the clutch pedal is pressed
    motion_scale: float
    force: Vec  # Gamma of eq. (7), N, master coordinates (0 unless following)
    state: str = "following"  # controller.follow: disabled, aligning, following, clutched
    jaw_command: float | None = None  # rad (m for a prismatic gripper); None: the robot has no jaw
    jaw: float | None = None  # the jaw's value now (moves toward jaw_command at the scene's jaw_rate)
    alignment: str = "offset"  # offset or absolute
    alignment_tolerance: float = 0.0  # rad
    alignment_error: float = 0.0  # rad from the registered master orientation to the tool's orientation setpoint
    align_wxyz: Vec = (1.0, 0.0, 0.0, 0.0)  # the master orientation that matches the tool's setpoint (aligned)
    translation_locked: bool = False
    rotation_locked: bool = False
    registration: str = "world"  # world or camera: the frame master motion is expressed in
    registration_wxyz: Vec = (1.0, 0.0, 0.0, 0.0)  # master -> world rotation now
    poses: int = 0  # pose inputs applied since the start

    @property
    def force_n(self) -> float:
        return math.sqrt(sum(f * f for f in self.force))

    def inputs(self) -> tuple:
        """What the operator sets (``MASTER_INPUTS``), without what the loop computes from it
        (force, jaw, state, alignment error): equal before and after only if nobody moved it."""
        return tuple(getattr(self, k) for k in MASTER_INPUTS)

    def to_json(self) -> dict:
        return {"name": self.name, "robot": self.robot, "position": list(self.position), "wxyz": list(self.wxyz),
                "clutch": self.clutch, "motion_scale": self.motion_scale, "force": list(self.force),
                "force_n": self.force_n, "state": self.state, "jaw_command": self.jaw_command, "jaw": self.jaw,
                "alignment": {"mode": self.alignment, "tolerance": self.alignment_tolerance,
                              "error": self.alignment_error, "error_deg": math.degrees(self.alignment_error),
                              "aligned_wxyz": list(self.align_wxyz)},
                "locks": {"translation": self.translation_locked, "rotation": self.rotation_locked},
                "registration": {"frame": self.registration, "wxyz": list(self.registration_wxyz)},
                "poses": self.poses}


@dataclass(frozen=True)
class CameraState:
    """The scene's camera now: pose in the world (OpenCV convention: +z the view direction, +x
    right, +y down in the image), vertical field of view (rad), aspect (width / height)."""

    position: Vec
    wxyz: Vec
    fov: float
    aspect: float

    def to_json(self) -> dict:
        return {"position": list(self.position), "wxyz": list(self.wxyz), "fov": self.fov, "aspect": self.aspect}


@dataclass(frozen=True)
class ConstraintState:
    id: str
    kind: str  # the scene's constraint kind
    enabled: bool
    distance: float | None  # m (joint limits: smallest margin, rad or m); None when not measurable
    safe_distance: float
    violation: float  # >= 0: how far past the safe distance
    detail: str  # closest feature, cuboid wall, "joint"
    geometry: dict[str, Any] = field(default_factory=dict)  # live values now (kinds: LIVE), m and unit vectors

    def to_json(self) -> dict:
        return {"id": self.id, "kind": self.kind, "enabled": self.enabled, "distance": self.distance,
                "safe_distance": self.safe_distance, "violation": self.violation,
                "distance_mm": _mm(self.distance), "safe_distance_mm": 1e3 * self.safe_distance,
                "violation_mm": 1e3 * self.violation, "detail": self.detail, "geometry": dict(self.geometry)}


@dataclass(frozen=True)
class SolverState:
    name: str
    ok: bool
    status: str
    solve_time: float  # s
    failed_solves: int

    def to_json(self) -> dict:
        return {"name": self.name, "ok": self.ok, "status": self.status, "solve_time": self.solve_time,
                "failed_solves": self.failed_solves}


@dataclass(frozen=True)
class Params:
    alpha: float
    beta: float
    eta: float  # 1/s
    eta_d: float  # 1/s
    dt: float  # s
    eta_f: float  # N/m
    eta_V: float  # N s/m

    def to_json(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Snapshot:
    scene: str
    time: float  # s of simulated time
    steps: int
    robots: tuple[RobotState, ...]
    masters: tuple[MasterState, ...]
    constraints: tuple[ConstraintState, ...]
    solver: SolverState
    params: Params
    operator_present: bool = True  # without an operator no master drives its robot
    camera: CameraState | None = None

    def robot(self, name: str) -> RobotState:
        return next(r for r in self.robots if r.name == name)

    def master(self, name: str) -> MasterState:
        return next(m for m in self.masters if m.name == name)

    def constraint(self, cid: str) -> ConstraintState:
        return next(c for c in self.constraints if c.id == cid)

    def to_json(self) -> dict:
        return {"scene": self.scene, "time": self.time, "steps": self.steps,
                "robots": [r.to_json() for r in self.robots], "masters": [m.to_json() for m in self.masters],
                "constraints": [c.to_json() for c in self.constraints], "solver": self.solver.to_json(),
                "params": self.params.to_json(), "operator_present": self.operator_present,
                "camera": None if self.camera is None else self.camera.to_json()}
