"""The Session's side of scripted robots (``scripted``): the commands' handlers, each period's
desired poses of the motions under way, and the handovers between a master and a script.

``Driving`` is a mixin of ``Session``: it reads and writes the session's desired poses and
masters through its state object (``arrays``: ``state.PeriodArrays``) and its drivers
(``drivers``: one ``RobotDriver`` per robot).
"""

from __future__ import annotations

import numpy as np

from controller.trajectory import CartesianMove, JointMove

from . import scripted as sc
from .errors import InputError


class Driving:
    """Scripted-robot commands and motions of a Session (see the module docstring)."""

    def _build_drivers(self) -> None:
        masters = {m.robot: m.name for m in self.scene.masters}
        self._master_of = {self.scene.robot_index(r): n for r, n in masters.items()}
        self.drivers = [sc.RobotDriver("master" if i in self._master_of else "commands")
                        for i in range(len(self.robots))]

    # ------------------------------------------------------------------ handlers
    def _motion(self, c) -> None:
        """servo_cp, move_cp, servo_jp, move_jp."""
        i = self.scene.robot_index(c.robot)
        d = self.drivers[i]
        d.require_enabled(c.robot, c.op)
        self._take(i)
        d.motion, d.homing = None, False
        if isinstance(c, sc.MoveCp):
            t_d, r_d = self.arrays.target(i)
            self._start(i, CartesianMove.plan(t_d, r_d, c.position, c.wxyz, *self._cartesian_limits()))
        elif isinstance(c, sc.MoveJp):
            self._start(i, self._joint_move(i, c.q))
        elif isinstance(c, sc.ServoCp):
            self._set_target(i, c.position, c.wxyz)
        else:
            k = self.robots[i].kinematics(np.array(c.q))
            self._set_target(i, k.tip.t, k.rotation.r)

    def _jaw_motion(self, c) -> None:
        """jaw/servo_jp, jaw/move_jp: the jaw command of the robot's master."""
        i = self.scene.robot_index(c.robot)
        d = self.drivers[i]
        d.require_enabled(c.robot, c.op)
        self._take(i)
        self.arrays.masters.edit()[self._master_of[i]].jaw_command = c.angle
        d.jaw_goal = c.angle if isinstance(c, sc.JawMoveJp) else None

    def _state_command(self, c: sc.StateCommand) -> None:
        i = self.scene.robot_index(c.robot)
        d, what = self.drivers[i], c.command
        if what == "resume" and d.state != "PAUSED":
            raise InputError(f"state_command: resume: robot {c.robot!r} is {d.state}, not PAUSED; allowed: "
                             "resume after pause")
        if what in ("enable", "resume"):
            d.state, d.reason = "ENABLED", ""
        elif what == "disable":
            d.state, d.motion, d.homing, d.jaw_goal = "DISABLED", None, False, None
        elif what == "pause":
            d.require_enabled(c.robot, "pause")
            d.state = "PAUSED"
        elif what == "unhome":
            d.homed = False
        else:  # home: a move_jp to q_home
            d.require_enabled(c.robot, "home")
            self._take(i)
            self._start(i, self._joint_move(i, self.rig.q_home[i]))
            d.homing = True
        self._sync_master(i)

    def _driver(self, c: sc.SetDriver) -> None:
        i = self.scene.robot_index(c.robot)
        d = self.drivers[i]
        d.driver = c.driver
        if c.driver == "master":
            d.motion, d.homing, d.jaw_goal = None, False, None
        self._sync_master(i)

    # ------------------------------------------------------------------ every period
    def _scripted_period(self) -> None:
        """Before a period: each motion's desired pose at the time the period reaches (a paused
        motion waits); a finished one ends, a home marks the robot homed."""
        dt = self.params.dt
        t = self.t + dt
        for i, d in enumerate(self.drivers):
            m = d.motion
            if m is None:
                continue
            if d.state == "PAUSED":
                d.started += dt
                continue
            elapsed = t - d.started
            if isinstance(m, CartesianMove):
                self._set_target(i, *m.pose(elapsed))
            else:
                k = self.robots[i].kinematics(m.q(elapsed))
                self._set_target(i, k.tip.t, k.rotation.r)
            if elapsed >= m.duration:
                d.motion = None
                d.homed = d.homed or d.homing
                d.homing = False

    def _scripted_after(self, ok: bool, status: str) -> None:
        """After a period: a jaw move ends at its goal; a failed QP faults the scripted robots."""
        for i, d in enumerate(self.drivers):
            if d.jaw_goal is not None and self.masters[self._master_of[i]].jaw == d.jaw_goal:
                d.jaw_goal = None
            if not ok and d.driver == "commands" and d.state == "ENABLED":
                d.state, d.reason, d.motion, d.homing = "FAULT", status, None, False

    # ------------------------------------------------------------------ handovers
    def _take(self, i: int) -> None:
        """A script takes robot i from its master (the master holds, its force is zero)."""
        self.drivers[i].driver = "commands"
        self._sync_master(i)

    def _sync_master(self, i: int) -> None:
        """Robot i's master drives it exactly when ``drives_master``: released, it holds; taken
        back, it re-anchors at the desired pose now, so nothing jumps."""
        name = self._master_of.get(i)
        if name is None:
            return
        m = self.arrays.masters.edit()[name]
        drives = self.drivers[i].drives_master
        if drives == m.drives:
            return
        m.drives = drives
        m.follow.state = "disabled"
        m.force = np.zeros(3)
        m.mapping.hold_at(*self.arrays.target(i))

    # ------------------------------------------------------------------ helpers
    def _set_target(self, i: int, t_d, r_d) -> None:
        self.arrays.set_target(i, t_d, r_d)

    def _start(self, i: int, motion) -> None:
        d = self.drivers[i]
        d.motion, d.started = motion, self.t

    def _cartesian_limits(self) -> tuple[float, float, float, float]:
        m = self.scene.motion
        return m.linear_velocity, m.linear_acceleration, m.angular_velocity, m.angular_acceleration

    def _joint_move(self, i: int, goal) -> JointMove:
        r, m, k = self.robots[i], self.scene.motion, self.drivers[i].ratio
        return JointMove.plan(self.arrays.joints(i), goal, k * m.joint_velocity * r.qd_max,
                              k * m.joint_acceleration * r.qd_max)

    def _trajectory_ratio(self, c: sc.SetTrajectoryRatio) -> None:
        self.drivers[self.scene.robot_index(c.robot)].ratio = c.ratio

    _DRIVING_HANDLERS = {sc.ServoCp: _motion, sc.MoveCp: _motion, sc.ServoJp: _motion, sc.MoveJp: _motion,
                         sc.JawServoJp: _jaw_motion, sc.JawMoveJp: _jaw_motion, sc.StateCommand: _state_command,
                         sc.SetDriver: _driver, sc.SetTrajectoryRatio: _trajectory_ratio}
