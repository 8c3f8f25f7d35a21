"""Scene files (scenes/*.toml): the schema, its validation and loading.

A scene declares robots, masters, controller and impedance parameters, world geometry
(``schema``) and constraints (one entry per kind, ``kinds``). Every value is SI (m, rad, s,
N). A bad file gives one ``SceneError`` line per problem, naming the file, the key path, the
value and what is allowed. What depends on the robot models (q_home against the joints,
wrists) is checked when the scene is built (``rig.Rig``).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BeforeValidator,
    Field,
    StrictBool,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from .camera import CameraSpec
from .catalog import SceneCatalog, SceneEntry
from .errors import SceneError, problem_line
from .kinds import KIND_NAMES, KINDS, ConstraintSpec
from .robot_spec import RobotSpec
from .schema import Name, NonNegative, Pose, Positive, Strict, Unit, UnitQuat, WorldSpec, _number

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"
DEFAULT_SCENE = "dvrk_peg_transfer"
DEFAULT_SOLVER = "daqp"


DEFAULT_ALIGNMENT_TOLERANCE = math.radians(5.0)  # rad
DEFAULT_JAW_RATE = 2.0 * math.pi  # rad/s: the dVRK's jaw rate
Tolerance = Annotated[float, BeforeValidator(_number), Field(gt=0.0, le=math.pi, allow_inf_nan=False)]


class MasterSpec(Strict):
    """A master handle driving ``robot``. ``registration``: the frame its motion is expressed in,
    ``"world"`` or ``"camera"`` (the scene's camera: a step along master +x moves the tool right in
    the image); ``registration_wxyz`` turns master axes into that frame's. ``alignment``:
    ``"offset"`` (the orientation offset of engaging is kept) or ``"absolute"`` (the master must
    come within ``alignment_tolerance`` rad of the tool's orientation setpoint before it drives it)."""

    name: Name
    robot: Name
    motion_scale: Positive
    registration: Literal["world", "camera"] = "world"
    registration_wxyz: UnitQuat = [1.0, 0.0, 0.0, 0.0]
    alignment: Literal["offset", "absolute"] = "offset"
    alignment_tolerance: Tolerance = DEFAULT_ALIGNMENT_TOLERANCE
    start: Pose



class ControllerSpec(Strict):
    """Problem (6) parameters; gains in 1/s with an explicit control period dt (s)."""

    dt: Annotated[float, BeforeValidator(_number), Field(gt=0.0, le=0.05, allow_inf_nan=False)] = 0.001
    alpha: Unit
    beta: Unit
    eta: Positive
    eta_d: Positive
    Lambda_R: NonNegative
    Lambda_F: NonNegative
    solver: str = DEFAULT_SOLVER
    joint_limit_gain: Positive = 10.0
    discretization: Literal["predictive", "plain"] = "predictive"

    @field_validator("eta_d", "joint_limit_gain")
    @classmethod
    def _discrete_stable(cls, v: float, info: ValidationInfo) -> float:
        dt = info.data.get("dt", 0.001)
        if v * dt > (1.0 if info.field_name == "joint_limit_gain" else 0.999999):
            raise ValueError(f"must satisfy {info.field_name} * dt < 1 (discrete-time stability); "
                             f"with dt = {dt} s that is < {1.0 / dt:g} 1/s")
        return v

    @field_validator("solver")
    @classmethod
    def _known_solver(cls, v: str) -> str:
        from controller.solvers import available_solvers

        if v not in available_solvers():
            raise ValueError(f"unknown QP solver {v!r}; allowed: {', '.join(available_solvers())}")
        return v


class ImpedanceSpec(Strict):
    """eq. (7): stiffness eta_f (N/m) and viscosity eta_V (N s/m)."""

    eta_f: NonNegative
    eta_V: NonNegative


class MotionSpec(Strict):
    """Limits of the motions a script commands (CRTK ``move_cp``, ``move_jp``, home): the
    tool's linear speed (m/s) and acceleration (m/s^2), its angular speed (rad/s) and
    acceleration (rad/s^2), and each joint's speed and acceleration as fractions of its
    ``qd_max`` (1 and 1/s)."""

    linear_velocity: Positive = 0.05
    linear_acceleration: Positive = 0.5
    angular_velocity: Positive = 1.0
    angular_acceleration: Positive = 5.0
    joint_velocity: Positive = 0.25
    joint_acceleration: Positive = 2.5


class Scene(Strict):
    id: Name
    title: str
    description: str = ""
    install: str = ""  # how to get what the scene needs (an optional package), shown while it is unavailable
    robots: list[RobotSpec] = Field(min_length=1)
    masters: list[MasterSpec] = []
    controller: ControllerSpec
    impedance: ImpedanceSpec
    world: WorldSpec = WorldSpec()
    constraints: list[ConstraintSpec] = []
    camera: CameraSpec | None = None
    require_operator: StrictBool = False  # true: sessions start without an operator (nothing follows)
    jaw_rate: Positive = DEFAULT_JAW_RATE  # rad/s: how fast a jaw moves toward its command
    motion: MotionSpec = MotionSpec()  # limits of scripted moves (move_cp, move_jp, home)

    @model_validator(mode="after")
    def _references(self):
        robots = [r.name for r in self.robots]
        _unique("robots", robots)
        _unique("masters", [m.name for m in self.masters])
        _unique("constraints", [c.id for c in self.constraints])
        if self.camera is not None and self.camera.robot is not None and self.camera.robot not in robots:
            raise _ref_error("camera.robot", self.camera.robot, "robot", robots)
        for i, m in enumerate(self.masters):
            if m.robot not in robots:
                raise _ref_error(f"masters[{i}].robot", m.robot, "robot", robots)
            if m.registration == "camera" and self.camera is None:
                raise ValueError(f"masters[{i}].registration: 'camera' needs a [camera] in the scene; "
                                 "allowed: world (or declare a camera)")
            if sum(x * x for x in m.start.position) > self.world.workspace_radius ** 2:
                raise ValueError(f"masters[{i}].start.position: outside the workspace bound "
                                 f"world.workspace_radius = {self.world.workspace_radius:g} m")
        for i, c in enumerate(self.constraints):
            if len(c.robots) != c.ROBOTS:
                raise ValueError(f"constraints[{i}].robots: kind {c.kind!r} acts on {c.ROBOTS} robot(s), "
                                 f"got {len(c.robots)}: {c.robots}")
            for j, r in enumerate(c.robots):
                if r not in robots:
                    raise _ref_error(f"constraints[{i}].robots[{j}]", r, "robot", robots)
            if len(set(c.robots)) != len(c.robots):
                raise ValueError(f"constraints[{i}].robots: {c.kind!r} needs {c.ROBOTS} different robots, "
                                 f"got {c.robots}")
            try:
                c.check(self.world)
            except ValueError as exc:
                raise ValueError(f"constraints[{i}].{exc}") from None
        return self

    def robot_index(self, name: str) -> int:
        return [r.name for r in self.robots].index(name)


def _unique(what: str, names: list[str]) -> None:
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{what}: names must be unique, repeated: {', '.join(dup)}")


def _ref_error(path: str, value: str, what: str, known: list[str]) -> ValueError:
    return ValueError(f"{path}: unknown {what} {value!r}; allowed: {', '.join(known) or '(none)'}")


def _constraint_key_owner(key: str) -> list[str]:
    return [k.model_fields["kind"].annotation.__args__[0] for k in KINDS if key in k.model_fields]


def _location(loc: tuple) -> str:
    parts = [p for i, p in enumerate(loc) if not (i == 2 and loc[0] == "constraints" and p in KIND_NAMES)]
    return ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in parts).replace(".[", "[")


def _message(err: dict) -> str:
    """One error of a scene validation, in words (an unknown key or kind says what is allowed)."""
    loc, kind = err["loc"], err["type"]
    msg = err["msg"].removeprefix("Value error, ")
    if kind == "union_tag_invalid":
        return f"kind: unknown constraint kind; allowed: {', '.join(repr(k) for k in KIND_NAMES)}"
    if kind == "union_tag_not_found":
        return f"kind: required key is missing; allowed: {', '.join(repr(k) for k in KIND_NAMES)}"
    if kind == "extra_forbidden":
        if loc[:1] == ("constraints",) and len(loc) == 4 and _constraint_key_owner(str(loc[3])):
            owners = _constraint_key_owner(str(loc[3]))
            return f"only for kind {', '.join(repr(k) for k in owners)}, not for kind {loc[2]!r}"
        return "unknown key (not part of the scene schema)"
    if kind == "missing":
        return "required key is missing"
    return msg


def _format(exc: ValidationError, source: str) -> str:
    lines = []
    for err in exc.errors():
        where = _location(err["loc"])
        msg = _message(err)
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            where, msg = (f"{where}.{msg.split(': ', 1)[0]}", msg.split(": ", 1)[1])
        got = f" (got {err['input']!r})" if where and err["type"] not in ("missing", "union_tag_not_found") else ""
        if err["type"] == "union_tag_invalid":
            got = f" (got {err['ctx']['tag']!r})"
        lines.append(problem_line(source, where, f"{msg}{got}"))
    return "\n".join(lines)


def parse_scene(data: dict[str, Any], source: str = "<scene>", folder: Path | None = None) -> Scene:
    """Validate a scene mapping; raise SceneError naming ``source`` and the key path. Relative
    paths in it (URDFs, package folders) are from ``folder`` (default: the working directory)."""
    try:
        return Scene.model_validate(data, context={"folder": folder or Path.cwd()})
    except ValidationError as exc:
        raise SceneError(_format(exc, source)) from None


def read_toml(path: str | Path) -> dict[str, Any]:
    """A scene file's data, or SceneError ``file: problem``."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, IsADirectoryError):
        raise SceneError(f"{path}: no such scene file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: not valid TOML: {exc}") from None


def load_scene_file(path: str | Path) -> Scene:
    path = Path(path)
    return parse_scene(read_toml(path), str(path), path.resolve().parent)


CATALOG = SceneCatalog(load_scene_file, read_toml, [SCENES_DIR])
"""The scenes this process knows: the built-in folder, plus any folder or file added to it
(``vfi-teleop serve --scenes-dir DIR --scene PATH.toml``). Every lookup by id goes through it."""


def scene_ids() -> list[str]:
    """The ids of the scenes that can be loaded (an unavailable one is in ``scene_entries``)."""
    return CATALOG.ids()


def scene_entries() -> list[SceneEntry]:
    """Every scene of the catalog, available or not (with the problem and how to fix it)."""
    return CATALOG.entries()


def load_scene(scene_id: str) -> Scene:
    """A scene of the catalog by id; SceneError for an unknown or unavailable one."""
    return CATALOG.load(scene_id)
