"""A scene's robots, built once: the models placed at their bases, checked home
configurations, and the scene's constraints built from its kind table.

A Rig is what the scene is made of, without any state that changes while it runs: the
Session steps on it, and a console draws it (robots, constraint shapes) without a Session.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from robots import Robot

from .errors import SceneError, problem_line
from .robot_spec import build_robot
from .shapes import Shape


def checked_home(robot: Robot, q_home, source: str, i: int) -> np.ndarray:
    """The scene's q_home of robot i (or the model's), checked for length and joint limits."""
    if q_home is None:
        return np.array(robot.q_home, dtype=float)
    q = np.asarray(q_home, dtype=float)
    if q.shape != (robot.n,):
        raise SceneError(problem_line(source, f"robots[{i}].q_home", f"expected {robot.n} values, one per joint "
                                      f"({', '.join(robot.joint_names)}), got {q.size}"))
    bad = np.flatnonzero((q < robot.q_min) | (q > robot.q_max))
    if bad.size:
        j = int(bad[0])
        raise SceneError(problem_line(source, f"robots[{i}].q_home[{j}]", f"{robot.joint_names[j]} = {q[j]} is "
                                      f"outside its limits [{robot.q_min[j]}, {robot.q_max[j]}]"))
    return q


class Rig:
    """The robots of ``scene`` (in scene order) and their home configurations ``q_home``;
    ``source`` (the scene's file, default its id) starts every problem's line."""

    def __init__(self, scene, source: str | None = None):
        self.scene = scene
        self.source = source or scene.id
        self.robots: list[Robot] = []
        self.q_home: list[np.ndarray] = []
        problems = []
        for i, spec in enumerate(scene.robots):  # every robot's problems, not only the first one's
            try:
                robot = build_robot(spec, self.source, i)
                self.q_home.append(checked_home(robot, spec.q_home, self.source, i))
                self.robots.append(robot)
            except SceneError as exc:
                problems.append(str(exc))
        cam = scene.camera
        if not problems and cam is not None and cam.robot is not None:
            robot = self.robots[scene.robot_index(cam.robot)]
            if not robot.model.existFrame(cam.frame):
                frames = [f.name for f in robot.model.frames if f.name != "universe"]
                problems.append(problem_line(self.source, "camera.frame", f"unknown frame {cam.frame!r} of robot "
                                             f"{cam.robot!r}; allowed: {', '.join(frames)}"))
        if problems:
            raise SceneError("\n".join(problems))
        for q in self.q_home:
            q.flags.writeable = False

    def robot_index(self, name: str) -> int:
        return self.scene.robot_index(name)

    def jaw_joint(self, i: int) -> str | None:
        """Robot i's jaw: its first display joint (the PSM's ``jaw``, the SmartArm's ``grasp``),
        or None when it has none."""
        joints = self.robots[i].display_joints
        return joints[0] if joints else None

    def jaw_range(self, i: int) -> tuple[float, float] | None:
        """(lowest, highest) value of robot i's jaw joint (rad; m for a prismatic gripper), from
        its URDF limits (unbounded without them); None without a jaw."""
        j = self.jaw_joint(i)
        if j is None:
            return None
        lim = self.robots[i].urdf.joint_map[j].limit
        lo = -math.inf if lim is None or lim.lower is None else float(lim.lower)
        hi = math.inf if lim is None or lim.upper is None else float(lim.upper)
        return lo, hi

    def jaw_home(self, i: int) -> float:
        """Robot i's jaw value at the start (its drawn default: 0 within its limits); NaN without a jaw."""
        j = self.jaw_joint(i)
        return math.nan if j is None else self.robots[i].display_cfg(self.q_home[i])[j]

    def wrist_length(self, i: int) -> float:
        """Distance (m) from robot i's shaft end b to its tool tip at home."""
        return self.robots[i].wrist_length(self.q_home[i])

    def build_constraints(self) -> list:
        """Each constraint of the scene as its controller object (VFI or JointLimits), in order."""
        return [cs.build(self) for cs in self.scene.constraints]

    @cached_property
    def shapes(self) -> dict[str, tuple[Shape, ...]]:
        """What to draw for each constraint, by id."""
        return {cs.id: cs.shapes(self) for cs in self.scene.constraints}
