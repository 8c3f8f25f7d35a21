"""``vfi-teleop check PATH.toml``: validate a scene file without serving it.

Every problem is one ``file:key: problem`` line: the schema's (all of them at once), then, for
each robot entry that is valid on its own, what its URDF says (missing or malformed file,
unknown frame, q_home, joints, meshes), even when other parts of the file are wrong. A good
scene gets a summary: each robot's DOF and joints, its tool tip and shaft at q_home, and each
constraint's distance and safe distance at the start, with a warning for each constraint
already violated there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .errors import SceneError
from .rig import Rig
from .robot_spec import RobotSpec, build_robot
from .scene import Scene, load_scene_file, read_toml


@dataclass
class CheckResult:
    problems: list[str] = field(default_factory=list)  # file:key: problem
    warnings: list[str] = field(default_factory=list)
    summary: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def _lines(exc: SceneError) -> list[str]:
    return str(exc).splitlines()


def _robot_problems(path: Path, data: dict) -> list[str]:
    """Each robot entry that validates alone, built: what its URDF says is wrong."""
    out: list[str] = []
    robots = data.get("robots")
    for i, entry in enumerate(robots if isinstance(robots, list) else []):
        try:
            spec = RobotSpec.model_validate(entry, context={"folder": path.resolve().parent})
        except ValidationError:
            continue  # the scene's own validation names these keys
        try:
            build_robot(spec, str(path), i)
        except SceneError as exc:
            out += _lines(exc)
    return out


def check_scene(path: str | Path) -> CheckResult:
    """Every problem of the scene file ``path``, or its summary."""
    path = Path(path)
    result = CheckResult()
    try:
        data = read_toml(path)
    except SceneError as exc:
        result.problems = _lines(exc)
        return result
    try:
        scene = load_scene_file(path)
    except SceneError as exc:
        result.problems = list(dict.fromkeys(_lines(exc) + _robot_problems(path, data)))
        return result
    try:
        rig = Rig(scene, str(path))
        built = rig.build_constraints()
    except SceneError as exc:
        result.problems = _lines(exc)
        return result
    _summarise(scene, rig, built, result)
    return result


def _mm(x: float) -> str:
    return f"{1e3 * x:.1f} mm" if math.isfinite(x) else "unbounded"


def _summarise(scene: Scene, rig: Rig, built: list, result: CheckResult) -> None:
    out = result.summary
    out.append(f"scene {scene.id!r}: {scene.title}")
    kins = [r.kinematics(q) for r, q in zip(rig.robots, rig.q_home)]
    for r, q, k in zip(rig.robots, rig.q_home, kins):
        out.append(f"robot {r.name!r}: {r.n} DOF, joints {', '.join(r.joint_names)}"
                   + (f"; display joints {', '.join(r.display_joints)}" if r.display_joints else ""))
        out.append(f"  at q_home {np.round(q, 4).tolist()}: tip {np.round(k.tip.t, 4).tolist()} m, "
                   f"shaft {np.round(k.shaft.a.t, 4).tolist()} -> {np.round(k.shaft.b.t, 4).tolist()} m")
    for cs, b in zip(scene.constraints, built):
        i = scene.robot_index(cs.robots[0])
        rep = cs.report(b, rig.q_home[i], kins)
        if cs.JOINT_SPACE:
            out.append(f"constraint {cs.id!r} ({cs.kind}): smallest joint margin {rep.distance:.4g} (rad or m)")
        else:
            out.append(f"constraint {cs.id!r} ({cs.kind}, {cs.zone} zone): distance {_mm(rep.distance)}, "
                       f"safe distance {_mm(rep.safe_distance)}" + ("" if cs.enabled else " (disabled)"))
        if rep.violation > 0.0 and cs.enabled:
            result.warnings.append(f"warning: constraint {cs.id!r} is violated at the start by {_mm(rep.violation)}"
                                   f" ({rep.detail or cs.kind}); the controller will push the robot out first")
