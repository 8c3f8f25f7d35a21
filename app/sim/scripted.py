"""Scripted robots: the CRTK commands a script sends a robot, and each robot's operating state.

A robot is driven either by its master (teleoperation, the default for a robot that has one)
or by commands (the default for a robot without a master). The commands, as CRTK names them:

    servo_cp   the tool's desired pose, from the next control period on
    servo_jp   a joint goal: the desired pose is the tool's pose at those joints
    move_cp    a goal pose reached along a straight line and a slerp, within the scene's
               ``[motion]`` limits (``controller.trajectory``); busy until it is reached
    move_jp    a joint goal reached along a segment of joint space; busy until it is reached
    jaw/servo_jp, jaw/move_jp   the jaw's opening (moving at the scene's jaw_rate)
    state_command  enable, disable, home (a move_jp to q_home), unhome, pause, resume

Every one sets the desired tool pose that Problem (6) tracks, so the VFIs hold: a goal behind
a constraint leaves the tool at the constraint, not through it (busy ends when the motion's
setpoint reaches its goal, as the dVRK's trajectory generator reports it).

Operating states (CRTK): ENABLED accepts motion commands; DISABLED and PAUSED hold the robot
(PAUSED keeps its motion, which ``resume`` continues); FAULT (the QP failed while a script
drove the robot: it held still) holds until ``enable``. A motion command in any state but
ENABLED is refused with the reason, and nothing changes.

Handover. A motion command takes the robot from its master: the master's mapping holds (its
force goes to zero) and the script's commands set the desired pose. ``driver`` "master" (or
``enable``/``resume`` of a master-driven robot) gives it back: the master re-anchors at the
desired pose the script left, so neither handover moves the tool.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from controller.trajectory import CartesianMove, JointMove

from .commands import Command, InputError, _known, _number, numbers, register, within_workspace
from .schema import unit_quaternion

OPERATING_STATES = ("DISABLED", "ENABLED", "PAUSED", "FAULT")
STATE_COMMANDS = ("enable", "disable", "home", "unhome", "pause", "resume")
DRIVERS = ("master", "commands")


@register
@dataclass(frozen=True)
class ServoCp(Command):
    """The tool's desired pose: position (m), rotation wxyz (unit)."""

    robot: str
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    op: ClassVar[str] = "servo_cp"


@register
@dataclass(frozen=True)
class MoveCp(ServoCp):
    """A goal pose reached along a smooth motion."""

    op: ClassVar[str] = "move_cp"


@register
@dataclass(frozen=True)
class ServoJp(Command):
    """A joint goal (rad or m, the robot's joint order)."""

    robot: str
    q: tuple[float, ...]
    op: ClassVar[str] = "servo_jp"


@register
@dataclass(frozen=True)
class MoveJp(ServoJp):
    """A joint goal reached along a smooth motion."""

    op: ClassVar[str] = "move_jp"


@register
@dataclass(frozen=True)
class JawServoJp(Command):
    """The jaw's opening (rad; m for a prismatic gripper)."""

    robot: str
    angle: float
    op: ClassVar[str] = "jaw/servo_jp"


@register
@dataclass(frozen=True)
class JawMoveJp(JawServoJp):
    """The jaw's opening, busy until the jaw is there."""

    op: ClassVar[str] = "jaw/move_jp"


@register
@dataclass(frozen=True)
class StateCommand(Command):
    """One of STATE_COMMANDS."""

    robot: str
    command: str
    op: ClassVar[str] = "state_command"


@register
@dataclass(frozen=True)
class SetDriver(Command):
    """Who drives the robot: ``"master"`` or ``"commands"``."""

    robot: str
    driver: str
    op: ClassVar[str] = "driver"


@register
@dataclass(frozen=True)
class SetTrajectoryRatio(Command):
    """The ratio (0, 1] the robot's joint moves (move_jp, home) scale the scene's [motion] joint
    velocity and acceleration limits by (the dVRK's trajectory_j/set_ratio)."""

    robot: str
    ratio: float
    op: ClassVar[str] = "trajectory_ratio"


# ---------------------------------------------------------------------- building, checked
def _robot(scene, name: Any) -> int:
    _known([r.name for r in scene.robots], name, "robot")
    return scene.robot_index(name)


def rotation(value: Any, field: str = "wxyz") -> tuple[float, ...]:
    """A unit quaternion (``schema.unit_quaternion``: normalised), else InputError naming ``field``."""
    try:
        return tuple(unit_quaternion(list(numbers(value, 4, field))))
    except ValueError as exc:
        raise InputError(f"{field}: a rotation {exc}; allowed: a unit quaternion") from None


def servo_cp(scene, robot: str, position: Any, wxyz: Any, cls: type = ServoCp) -> ServoCp:
    _robot(scene, robot)
    return cls(robot, within_workspace(scene, numbers(position, 3, "position")), rotation(wxyz))


def move_cp(scene, robot: str, position: Any, wxyz: Any) -> MoveCp:
    return servo_cp(scene, robot, position, wxyz, MoveCp)


def servo_jp(rig, robot: str, q: Any, cls: type = ServoJp) -> ServoJp:
    """A joint goal of the robot's n joints, each within its limits."""
    i = _robot(rig.scene, robot)
    r = rig.robots[i]
    values = numbers(q, r.n, "position")
    for j, (x, lo, hi) in enumerate(zip(values, r.q_min, r.q_max)):
        if not lo <= x <= hi:
            raise InputError(f"position[{j}]: {x:g} is outside joint {r.joint_names[j]!r}'s limits of robot "
                             f"{robot!r}; allowed: [{lo:g}, {hi:g}]")
    return cls(robot, values)


def move_jp(rig, robot: str, q: Any) -> MoveJp:
    return servo_jp(rig, robot, q, MoveJp)


def jaw_master(rig, robot: str) -> str:
    """The master whose jaw command is robot ``robot``'s jaw, else InputError."""
    _robot(rig.scene, robot)
    for m in rig.scene.masters:
        if m.robot == robot:
            return m.name
    raise InputError(f"robot {robot!r} has no master, whose jaw state its jaw would use; allowed: the robots "
                     f"{', '.join(m.robot for m in rig.scene.masters) or '(none)'}")


def jaw_servo_jp(rig, robot: str, angle: Any, cls: type = JawServoJp) -> JawServoJp:
    from .commands import jaw_angle

    return cls(robot, jaw_angle(rig, jaw_master(rig, robot), _number(angle, "position"), "position"))


def jaw_move_jp(rig, robot: str, angle: Any) -> JawMoveJp:
    return jaw_servo_jp(rig, robot, angle, JawMoveJp)


def state_command(scene, robot: str, command: Any) -> StateCommand:
    _robot(scene, robot)
    if command not in STATE_COMMANDS:
        raise InputError(f"state_command: unknown {command!r}; allowed: {', '.join(STATE_COMMANDS)}")
    return StateCommand(robot, command)


def driver(scene, robot: str, who: Any) -> SetDriver:
    _robot(scene, robot)
    if who not in DRIVERS:
        raise InputError(f"driver: unknown {who!r}; allowed: {', '.join(DRIVERS)}")
    if who == "master" and not any(m.robot == robot for m in scene.masters):
        raise InputError(f"driver: robot {robot!r} has no master; allowed: commands")
    return SetDriver(robot, who)


def trajectory_ratio(scene, robot: str, ratio: Any) -> SetTrajectoryRatio:
    _robot(scene, robot)
    if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not 0.0 < ratio <= 1.0:
        raise InputError(f"ratio: {ratio!r} is not a ratio; allowed: a number in (0, 1]")
    return SetTrajectoryRatio(robot, float(ratio))


# ---------------------------------------------------------------------- a robot's state
@dataclass
class RobotDriver:
    """One robot's operating state and what drives it now. ``motion``: the move under way
    (a CartesianMove or JointMove) and ``started`` its start time (s of session time, moved
    on while paused); ``homing``: the move is a home; ``jaw_goal``: a jaw move's goal."""

    driver: str
    state: str = "ENABLED"
    homed: bool = True
    motion: Any = None
    started: float = 0.0
    homing: bool = False
    jaw_goal: float | None = None
    reason: str = ""
    ratio: float = 1.0  # trajectory_ratio: joint moves' share of the [motion] limits

    @property
    def busy(self) -> bool:
        return self.motion is not None or self.jaw_goal is not None

    @property
    def drives_master(self) -> bool:
        """Its master drives it now (teleoperation and enabled)."""
        return self.driver == "master" and self.state == "ENABLED"

    def require_enabled(self, robot: str, what: str) -> None:
        if self.state != "ENABLED":
            raise InputError(f"{what}: robot {robot!r} is {self.state}{f' ({self.reason})' if self.reason else ''}; "
                             "allowed: motion commands while ENABLED (state_command enable or resume)")

    def dump(self) -> dict:
        m = self.motion
        motion = None
        if isinstance(m, CartesianMove):
            motion = {"cp": [m.t0.tolist(), m.r0.tolist(), m.t1.tolist(), m.r1.tolist(), m.profile.T,
                             m.profile.ramp]}
        elif isinstance(m, JointMove):
            motion = {"jp": [m.q0.tolist(), m.q1.tolist(), m.profile.T, m.profile.ramp]}
        return {"driver": self.driver, "state": self.state, "homed": self.homed, "motion": motion,
                "started": self.started, "homing": self.homing, "jaw_goal": self.jaw_goal, "reason": self.reason,
                "ratio": self.ratio}

    @classmethod
    def load(cls, st: dict) -> RobotDriver:
        from controller.trajectory import Profile

        motion, m = None, st["motion"]
        if m is not None and "cp" in m:
            t0, r0, t1, r1, T, ramp = m["cp"]
            motion = CartesianMove(np.array(t0), np.array(r0), np.array(t1), np.array(r1), Profile(T, ramp))
        elif m is not None:
            q0, q1, T, ramp = m["jp"]
            motion = JointMove(np.array(q0), np.array(q1), Profile(T, ramp))
        return cls(st["driver"], st["state"], st["homed"], motion, st["started"], st["homing"], st["jaw_goal"],
                   st["reason"], st.get("ratio", 1.0))
