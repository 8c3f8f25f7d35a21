"""How an environment drives a robot's desired tool pose: the one place that talks to the session.

``Driver.servo(i, position, wxyz, jaw)`` sets robot i's desired tool pose (m, world; unit
quaternion) and jaw opening (rad) from the next control period on, through the session's
scripted-robot commands (``app.sim.scripted``), which Problem (6) tracks under the VFIs.
"""

from __future__ import annotations

import math

import numpy as np

from ..sim.session import Session


class Driver:
    """Drives the robots of ``session`` by CRTK commands (``servo_cp``, the jaw's ``servo_jp``):
    the first command takes a robot from its master, if it has one (the master's mapping holds);
    a robot the QP left in FAULT is enabled again first."""

    def __init__(self, session: Session):
        self.session = session
        self.master_of = {}
        for m in session.scene.masters:
            self.master_of.setdefault(session.scene.robot_index(m.robot), m.name)
        self.faults = 0

    def reset(self) -> None:
        """After the session's reset."""
        self.faults = 0

    def servo(self, i: int, position, wxyz, jaw: float | None = None) -> None:
        s = self.session
        name = s.robots[i].name
        if s.drivers[i].state != "ENABLED":
            self.faults += 1
            s.state_command(name, "enable")
        s.servo_cp(name, position, wxyz)
        if jaw is not None:
            s.jaw_servo_jp(name, float(jaw))

    def jaw(self, i: int) -> float:
        name = self.master_of.get(i)
        return math.nan if name is None else float(self.session.masters[name].jaw)

    def registration(self, i: int) -> tuple[np.ndarray, float]:
        """(r_reg, motion scale) of robot i's master, for eq. (7) (identity and 1 without one)."""
        name = self.master_of.get(i)
        if name is None:
            return np.array([1.0, 0.0, 0.0, 0.0]), 1.0
        mp = self.session.masters[name].mapping
        return np.asarray(mp.r_reg, float), float(mp.motion_scale)
