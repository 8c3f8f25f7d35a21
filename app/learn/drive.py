"""How an environment drives a robot's desired tool pose: the one place that talks to the session.

``Driver.servo(i, position, wxyz, jaw)`` sets robot i's desired tool pose (m, world; unit
quaternion) and jaw opening (rad) from the next control period on.
"""

from __future__ import annotations

import math

import numpy as np

from controller.dq import qmul

from ..sim.session import Session


def _conj(r: np.ndarray) -> np.ndarray:
    return np.array([r[0], -r[1], -r[2], -r[3]])


class Driver:
    """Drives the robots of ``session`` through their masters: the master pose whose mapped
    desired pose is the one asked for (the inverse of the mapping: registration, motion scale,
    the orientation offset captured at engage)."""

    def __init__(self, session: Session):
        self.session = session
        self.master_of = {}
        for m in session.scene.masters:
            self.master_of.setdefault(session.scene.robot_index(m.robot), m.name)

    def reset(self) -> None:
        """After the session's reset."""

    def _master(self, i: int):
        name = self.master_of.get(i)
        if name is None:
            raise ValueError(f"robot {self.session.robots[i].name!r} has no master to drive it")
        return name, self.session.masters[name]

    def servo(self, i: int, position, wxyz, jaw: float | None = None) -> None:
        s = self.session
        name, m = self._master(i)
        mp = m.mapping
        t_d, _ = mp.desired(m.position, m.wxyz)
        p = m.position + mp.to_master(np.asarray(position, float) - t_d)
        r_off = mp._anchor[2]
        r_m = qmul(qmul(_conj(mp.r_reg), np.asarray(wxyz, float)), _conj(r_off))
        s.set_master_pose(name, p, r_m)
        if jaw is not None:
            s.set_jaw(name, float(jaw))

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
