"""A scene's ``[[robots]]`` entry: a built-in model, or any URDF with the tool it carries.

    [[robots]]
    name = "arm"
    urdf = "robots/my_arm.urdf"        # relative to the scene file, absolute, or package://...
    package_dirs = ["."]               # where package:// URIs are looked up (then $ROS_PACKAGE_PATH)
    base = { position = [0.4, 0.0, 0.0], wxyz = [0, 0, 0, 1] }
    q_home = [...]
    display_joints = ["finger_joint1"] # drawn, not controlled
    velocity_limit = 2.0               # rad/s or m/s for joints whose URDF gives none
    [robots.tool]
    tip_frame = "link7"
    tip_offset = [0.0, 0.0, 0.30]      # m, in tip_frame
    shaft_frame = "link7"              # default: tip_frame
    shaft_axis = "z"                   # or three numbers
    shaft_ends = [0.05, 0.30]          # m along the axis from the shaft frame's origin

Paths are resolved when the scene is read (relative to the scene file's folder; the file
reader passes it as the validation context ``folder``), so a scene's data names absolute files
only. A ``package_dirs`` entry may name a folder inside an installed Python distribution,
``{ python = "example-robot-data", path = "cmeel.prefix/share" }``. What depends on the URDF
itself (frames, joints, limits, meshes) is checked when the robot is built (``build_robot``).
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationInfo, field_validator, model_validator

from robots import MODELS, Robot, RobotModelError
from robots.loading import AXES
from robots.resources import ResourceError, resolve_from

from .errors import SceneError, problem_line
from .schema import Finite, Name, Pose, Positive, Strict, Vec2, Vec3

TOOL_RADIUS = 0.0025  # m: a 5 mm laparoscopic tool, as drawn
SCENE_KEYS = {  # Robot's argument names (RobotModelError.key) -> the scene keys of a robots[i] entry
    "tip_frame": "tool.tip_frame", "shaft_frame": "tool.shaft_frame", "shaft_axis": "tool.shaft_axis",
    "shaft_ends": "tool.shaft_ends", "tip_offset": "tool.tip_offset",
}
URDF_ONLY = ("urdf", "package_dirs", "display_joints", "forceps_joints", "velocity_limit", "tool")


class PythonDir(Strict):
    """A folder inside an installed Python distribution (``pip install NAME``)."""

    python: str
    path: str = ""


class ToolSpec(Strict):
    """The tool a URDF robot carries: its tip and its straight shaft (what the constraints act on)."""

    tip_frame: str = Field(min_length=1)
    tip_offset: Vec3 = [0.0, 0.0, 0.0]
    shaft_frame: str | None = None
    shaft_axis: str | Vec3 = "z"
    shaft_ends: Vec2
    radius: Positive = TOOL_RADIUS

    @field_validator("shaft_axis")
    @classmethod
    def _axis(cls, v):
        if isinstance(v, str) and v not in AXES:
            raise ValueError(f"unknown axis {v!r}; allowed: {', '.join(AXES)} or three numbers")
        if not isinstance(v, str) and sum(x * x for x in v) < 1e-18:
            raise ValueError("the tool axis has zero length; give a non-zero vector or one of "
                             f"{', '.join(AXES)}")
        return v

    @field_validator("shaft_ends")
    @classmethod
    def _ends(cls, v):
        if abs(v[1] - v[0]) < 1e-6:
            raise ValueError("the two ends (m along shaft_axis) must differ; the second is the tool-tip side")
        return v


def _folder(info: ValidationInfo) -> Path:
    return Path((info.context or {}).get("folder", "."))


def _python_dir(d: PythonDir) -> Path:
    try:
        dist = metadata.distribution(d.python)
    except metadata.PackageNotFoundError:
        raise ValueError(f"Python package {d.python!r} is not installed (pip install {d.python})") from None
    return Path(str(dist.locate_file(d.path))).resolve()


class RobotSpec(Strict):
    """One robot: ``model`` (a built-in: psm, smartarm) or ``urdf`` with its ``tool``."""

    name: Name
    model: str | None = None
    package_dirs: list[str | PythonDir] = []
    urdf: str | None = None
    base: Pose
    q_home: list[Finite] | None = None
    display_joints: list[str] = []
    forceps_joints: list[str] = []
    velocity_limit: Positive | None = None
    tool: ToolSpec | None = None

    @field_validator("model")
    @classmethod
    def _known_model(cls, v: str | None) -> str | None:
        if v is not None and v not in MODELS:
            raise ValueError(f"unknown robot model {v!r}; allowed: {', '.join(sorted(MODELS))} (or give urdf)")
        return v

    @field_validator("package_dirs")
    @classmethod
    def _dirs(cls, v: list, info: ValidationInfo) -> list[str]:
        out = []
        for i, d in enumerate(v):
            path = _python_dir(d) if isinstance(d, PythonDir) else (_folder(info) / d).resolve()
            if not path.is_dir():
                raise ValueError(f"[{i}]: no such folder {path} (relative paths are from the scene file's folder)")
            out.append(str(path))
        return out

    @field_validator("urdf")
    @classmethod
    def _urdf(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is None:
            return None
        dirs = [Path(d) for d in info.data.get("package_dirs", [])]
        try:
            return str(resolve_from(v, _folder(info), dirs).resolve())
        except ResourceError as exc:
            raise ValueError(f"{exc} (relative paths are from the scene file's folder)") from None

    @model_validator(mode="after")
    def _one_kind(self):
        if (self.model is None) == (self.urdf is None):
            raise ValueError("give model (a built-in: " + ", ".join(sorted(MODELS)) + ") or urdf (a file), not "
                             + ("both" if self.model else "neither"))
        if self.model is not None:
            given = [k for k in URDF_ONLY if getattr(self, k) not in (None, [])]  # as dumped: defaults
            if given:
                raise ValueError(f"{', '.join(given)}: only for a robot given by urdf, not by model {self.model!r}")
        elif self.tool is None and self.urdf is not None:
            raise ValueError("tool: required for a robot given by urdf (tip_frame, shaft_ends, ...)")
        return self


def build_robot(spec: RobotSpec, source: str, i: int) -> Robot:
    """Robot i of a scene, placed at its base; SceneError lines ``source: robots[i].key: problem``."""
    try:
        if spec.model is not None:
            robot = MODELS[spec.model](name=spec.name)
        else:
            t = spec.tool
            robot = Robot.from_urdf(
                spec.urdf, tip_frame=t.tip_frame, shaft_frame=t.shaft_frame or t.tip_frame, shaft_axis=t.shaft_axis,
                shaft_ends=tuple(t.shaft_ends), tip_offset=t.tip_offset, q_home=spec.q_home,
                display_joints=spec.display_joints, forceps_joints=spec.forceps_joints, name=spec.name,
                package_dirs=spec.package_dirs, velocity_limit=spec.velocity_limit)
        robot.set_base(spec.base.position, spec.base.wxyz)
    except RobotModelError as exc:
        raise SceneError("\n".join(problem_line(source, f"robots[{i}].{SCENE_KEYS.get(k, k)}", m)
                                   for k, m in exc.problems)) from None
    return robot


def describe(spec: RobotSpec) -> dict[str, Any]:
    """What the API shows of a robot entry (a URDF by its file name: no server paths)."""
    out: dict[str, Any] = {"name": spec.name, "model": spec.model, "base": spec.base.model_dump()}
    if spec.urdf is not None:
        out["urdf"] = Path(spec.urdf).name
    return out
