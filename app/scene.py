"""Scene files (scenes/*.toml): schema, validation and loading.

A scene declares robots, masters, controller and impedance parameters, world
geometry and constraints. Every value is SI (m, rad, s, N). A bad file gives one
``SceneError`` naming the file, the key path, the value and what is allowed.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictBool,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"
DEFAULT_SCENE = "dvrk_peg_transfer"

def _number(v: Any) -> Any:
    if isinstance(v, bool):  # TOML true/false is not a number
        raise ValueError("expected a number, got a boolean")
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError("Input should be a finite number (no NaN or infinity)")
    return v


Finite = Annotated[float, BeforeValidator(_number), Field(allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Vec2 = Annotated[list[Finite], Field(min_length=2, max_length=2)]
Quat = Annotated[list[Finite], Field(min_length=4, max_length=4)]
Positive = Annotated[float, BeforeValidator(_number), Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, BeforeValidator(_number), Field(ge=0.0, allow_inf_nan=False)]
Unit = Annotated[float, BeforeValidator(_number), Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Name = Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_\-]*$", max_length=64)]


class SceneError(ValueError):
    """A scene file that does not validate; the message says where and what is allowed."""


def _unit_quaternion(v: list[float]) -> list[float]:
    n = math.sqrt(sum(x * x for x in v))
    if abs(n - 1.0) > 1e-6:
        raise ValueError(f"must be a unit quaternion [w, x, y, z] (norm 1 within 1e-6), norm is {n:.6g}")
    return [x / n for x in v]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Pose(Strict):
    position: Vec3
    wxyz: Quat = [1.0, 0.0, 0.0, 0.0]

    @field_validator("wxyz")
    @classmethod
    def _unit(cls, v):
        return _unit_quaternion(v)


class RobotSpec(Strict):
    name: Name
    model: str
    base: Pose
    q_home: list[Finite] | None = None

    @field_validator("model")
    @classmethod
    def _known_model(cls, v: str) -> str:
        from robots import MODELS

        if v not in MODELS:
            raise ValueError(f"unknown robot model {v!r}; allowed: {', '.join(sorted(MODELS))}")
        return v


class MasterSpec(Strict):
    name: Name
    robot: Name
    motion_scale: Positive
    registration_wxyz: Quat = [1.0, 0.0, 0.0, 0.0]
    start: Pose

    @field_validator("registration_wxyz")
    @classmethod
    def _unit(cls, v):
        return _unit_quaternion(v)


class ControllerSpec(Strict):
    """Problem (6) parameters; gains in 1/s with an explicit control period dt (s)."""

    dt: Annotated[float, BeforeValidator(_number), Field(gt=0.0, le=0.05, allow_inf_nan=False)] = 0.001
    alpha: Unit
    beta: Unit
    eta: Positive
    eta_d: Positive
    Lambda_R: NonNegative
    Lambda_F: NonNegative
    solver: str = "gi"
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


class Board(Strict):
    """A peg board: a box whose top face is at center z + size z / 2."""

    center: Vec3
    size: Vec3
    peg_height: Positive = 0.030
    peg_diameter: Positive = 0.003
    pegs: list[Vec2] = []  # (x, y) in m, relative to the board centre

    @field_validator("size")
    @classmethod
    def _positive(cls, v):
        if min(v) <= 0.0:
            raise ValueError("every board dimension must be > 0 m")
        return v


class Box(Strict):
    """A cuboid: centre, half extents along its axes, orientation."""

    center: Vec3
    half_extents: Vec3
    wxyz: Quat = [1.0, 0.0, 0.0, 0.0]

    @field_validator("wxyz")
    @classmethod
    def _unit(cls, v):
        return _unit_quaternion(v)

    @field_validator("half_extents")
    @classmethod
    def _positive(cls, v):
        if min(v) <= 0.0:
            raise ValueError("every half extent must be > 0 m")
        return v


class PlaneSpec(Strict):
    """A plane through ``point`` with normal ``normal`` (the allowed side)."""

    point: Vec3
    normal: Vec3

    @field_validator("normal")
    @classmethod
    def _nonzero(cls, v):
        if math.sqrt(sum(x * x for x in v)) < 1e-9:
            raise ValueError("the normal must be a non-zero vector")
        return v


class Body(Strict):
    """Display-only anatomy: an ellipsoid (e.g. the infant's chest) with semi-axes (m)."""

    center: Vec3
    semi_axes: Vec3
    color: Annotated[list[int], Field(min_length=3, max_length=3)] = [230, 190, 170]


class WorldSpec(Strict):
    board: Board | None = None
    planes: dict[Name, PlaneSpec] = {}
    boxes: dict[Name, Box] = {}
    entry_points: dict[Name, Vec3] = {}
    bodies: dict[Name, Body] = {}


ConstraintKind = Literal["shaft-shaft", "tip-tip", "tip-plane", "entry-sphere", "workspace-cuboid", "joint-limits"]
ROBOTS_PER_KIND = {"shaft-shaft": 2, "tip-tip": 2, "tip-plane": 1, "entry-sphere": 1,
                   "workspace-cuboid": 1, "joint-limits": 1}


class ConstraintSpec(Strict):
    """One constraint. ``robots`` names the robot(s) it acts on; ``plane``, ``entry_point``
    or ``box`` names world geometry ("board" is the board's top face)."""

    id: Name
    kind: ConstraintKind
    robots: list[Name]
    d_safe: NonNegative = 0.0
    zone: Literal["restricted", "safe"] | None = None
    plane: Name | None = None
    entry_point: Name | None = None
    box: Name | None = None
    segments: list[Literal["shaft", "wrist"]] | None = None  # shaft-shaft: which segment of each robot
    enabled: StrictBool = True


class Scene(Strict):
    id: Name
    title: str
    description: str = ""
    robots: list[RobotSpec] = Field(min_length=1)
    masters: list[MasterSpec] = []
    controller: ControllerSpec
    impedance: ImpedanceSpec
    world: WorldSpec = WorldSpec()
    constraints: list[ConstraintSpec] = []

    @model_validator(mode="after")
    def _references(self):
        robots = [r.name for r in self.robots]
        _unique("robots", robots)
        _unique("masters", [m.name for m in self.masters])
        _unique("constraints", [c.id for c in self.constraints])
        for i, m in enumerate(self.masters):
            if m.robot not in robots:
                raise _ref_error(f"masters[{i}].robot", m.robot, "robot", robots)
        planes = list(self.world.planes) + (["board"] if self.world.board else [])
        for i, c in enumerate(self.constraints):
            need = ROBOTS_PER_KIND[c.kind]
            if len(c.robots) != need:
                raise ValueError(f"constraints[{i}].robots: kind {c.kind!r} acts on {need} robot(s), "
                                 f"got {len(c.robots)}: {c.robots}")
            for j, r in enumerate(c.robots):
                if r not in robots:
                    raise _ref_error(f"constraints[{i}].robots[{j}]", r, "robot", robots)
            if need == 2 and c.robots[0] == c.robots[1]:
                raise ValueError(f"constraints[{i}].robots: {c.kind!r} needs two different robots")
            ref = {"tip-plane": ("plane", planes), "entry-sphere": ("entry_point", list(self.world.entry_points)),
                   "workspace-cuboid": ("box", list(self.world.boxes))}.get(c.kind)
            if ref is not None:
                key, known = ref
                value = getattr(c, key)
                if value is None:
                    raise ValueError(f"constraints[{i}].{key}: required for kind {c.kind!r}; "
                                     f"allowed: {', '.join(known) or '(none declared in [world])'}")
                if value not in known:
                    raise _ref_error(f"constraints[{i}].{key}", value, key.replace("_", " "), known)
            if c.segments is not None and (c.kind != "shaft-shaft" or len(c.segments) != 2):
                raise ValueError(f"constraints[{i}].segments: only for kind 'shaft-shaft', two of 'shaft', "
                                 f"'wrist' (one per robot), got {c.segments} for kind {c.kind!r}")
            if c.kind == "entry-sphere" and c.d_safe <= 0.0:
                raise ValueError(f"constraints[{i}].d_safe: an entry sphere needs a radius > 0 m, got {c.d_safe}")
        return self

    def robot_index(self, name: str) -> int:
        return [r.name for r in self.robots].index(name)


def _unique(what: str, names: list[str]) -> None:
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{what}: names must be unique, repeated: {', '.join(dup)}")


def _ref_error(path: str, value: str, what: str, known: list[str]) -> ValueError:
    return ValueError(f"{path}: unknown {what} {value!r}; allowed: {', '.join(known) or '(none)'}")


def _format(exc: ValidationError, source: str) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in err["loc"]).replace(".[", "[")
        msg = err["msg"].removeprefix("Value error, ")
        where = f"{loc}: " if loc else ""
        if err["type"] == "extra_forbidden":
            msg = "unknown key (not part of the scene schema)"
        elif err["type"] == "missing":
            msg = "required key is missing"
        got = f" (got {err['input']!r})" if loc and err["type"] not in ("missing",) else ""
        lines.append(f"{source}: {where}{msg}{got}")
    return "\n".join(lines)


def parse_scene(data: dict[str, Any], source: str = "<scene>") -> Scene:
    """Validate a scene mapping; raise SceneError naming ``source`` and the key path."""
    try:
        return Scene.model_validate(data)
    except ValidationError as exc:
        raise SceneError(_format(exc, source)) from None


def load_scene_file(path: str | Path) -> Scene:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SceneError(f"{path}: no such scene file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: not valid TOML: {exc}") from None
    scene = parse_scene(data, str(path))
    check_home_configurations(scene, str(path))
    return scene


def check_home_configurations(scene: Scene, source: str) -> None:
    """q_home of each robot: one value per QP joint, within the model's limits."""
    from robots import MODELS

    for i, spec in enumerate(scene.robots):
        if spec.q_home is None:
            continue
        robot = MODELS[spec.model](name=spec.name)
        q = spec.q_home
        if len(q) != robot.n:
            raise SceneError(f"{source}: robots[{i}].q_home: expected {robot.n} values, one per joint "
                             f"({', '.join(robot.joint_names)}), got {len(q)}")
        for j, v in enumerate(q):
            if not robot.q_min[j] <= v <= robot.q_max[j]:
                raise SceneError(f"{source}: robots[{i}].q_home[{j}] ({robot.joint_names[j]}) = {v} is outside "
                                 f"its limits [{robot.q_min[j]}, {robot.q_max[j]}]")


def scene_ids() -> list[str]:
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_scene(scene_id: str) -> Scene:
    """A scene of scenes/ by id (the file name without .toml)."""
    if scene_id not in scene_ids():
        raise SceneError(f"unknown scene {scene_id!r}; allowed: {', '.join(scene_ids())}")
    return load_scene_file(SCENES_DIR / f"{scene_id}.toml")
