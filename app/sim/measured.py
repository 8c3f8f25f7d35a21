"""A real arm's measurement as the session's state: ``SetMeasuredJoints`` (a remote robot's q and jaw).

A robot of a session may be a real arm reached over CRTK (``app.bridge.remote``). Its link streams
each good ``measured_js`` (and ``jaw/measured_js``) as this command, which the loop applies before
the next period, as it does a master pose:

    q     <- the measurement (rad or m, the robot's joint order); its kinematics at that q
    jaw   <- the measured jaw opening (its robot's master's jaw state), when given

The period then solves Problem (6) at the measured q and integrates, q + q_dot dt: that row's q is
the setpoint the link sends on ``servo_jp`` (and its jaw on ``jaw/servo_jp``). Between two
measurements (a 100 Hz arm, a 1 kHz loop) nothing sets q: each period integrates from the last
period's setpoint, as for a simulated robot, and the next measurement replaces it. So q after a
measurement is exactly the measurement + one period's q_dot dt, and a recording, which logs this
command as any other, re-runs bit for bit (``replay --check``).

``stamp`` is the measurement's own time stamp (s, the arm's clock): kept in the input log for the
latency from a measurement to its command; the period does not use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from controller import layout as lay
from controller import master_side as ms

from .commands import Command, _number, numbers, register
from .errors import InputError
from .scripted import _robot


@register
@dataclass(frozen=True)
class SetMeasuredJoints(Command):
    """A remote robot's measured joints (rad or m), its jaw (rad; None: no jaw measurement) and the
    measurement's stamp (s, the arm's clock; None: unknown)."""

    robot: str
    q: tuple[float, ...]
    jaw: float | None = None
    stamp: float | None = None
    op: ClassVar[str] = "measured_js"


def measured_joints(rig, robot: str, q: Any, jaw: Any = None, stamp: Any = None) -> SetMeasuredJoints:
    """The measurement of ``robot``: its n finite joint values (not bounded by the joint limits: a
    real arm's measurement may sit a little past them); a finite jaw, clamped to the jaw joint's
    range, only for a robot with a master and a jaw; a finite stamp. InputError naming the field."""
    i = _robot(rig.scene, robot)
    values = numbers(q, rig.robots[i].n, "measured_js.position")
    angle = None
    if jaw is not None:
        angle = _number(jaw, "jaw/measured_js.position")
        rng = rig.jaw_range(i)
        if rng is None or not any(m.robot == robot for m in rig.scene.masters):
            raise InputError(f"jaw/measured_js: robot {robot!r} has no jaw a master drives; allowed: no jaw "
                             "measurement (jaw=None)")
        angle = min(max(angle, rng[0]), rng[1])
    t = None if stamp is None else _number(stamp, "measured_js.header.stamp")
    return SetMeasuredJoints(robot, values, angle, t)


def apply_measurement(session, c: SetMeasuredJoints) -> None:
    """Set robot ``c.robot``'s q (and its kinematics block and tip) and its jaw to the measurement."""
    i = session.scene.robot_index(c.robot)
    a = session.arrays
    q = a.joints(i)
    q[:] = c.q
    block = a.block(i)
    block[:] = lay.pack(session.robots[i].kinematics(q))
    a.tips[i] = block[lay.TIP_T:lay.TIP_T + 3]
    session._kins = None  # rebuilt from the blocks when asked
    if c.jaw is not None and not math.isnan(c.jaw):
        name = session._master_of[i]
        row = a.masters.pose_row(name)
        if row is not None:
            row[ms.JAW] = c.jaw
        else:
            a.masters.edit()[name].jaw = float(c.jaw)

