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


def turn(wxyz: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """exp(rotvec) * wxyz: a world-frame rotation step (rad), normalised."""
    angle = math.sqrt(float(rotvec @ rotvec))
    if angle == 0.0:
        return wxyz
    h = 0.5 * angle
    axis = rotvec / angle
    dq = np.array([math.cos(h), *(math.sin(h) * axis)])
    w1, x1, y1, z1 = dq
    w2, x2, y2, z2 = wxyz
    r = np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                  w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
    return r / math.sqrt(float(r @ r))


def workspace_box(workspace, n: int) -> np.ndarray:
    """(n, 2, 3): one box (low, high corners, m) for each of n robots, or ValueError."""
    w = np.asarray(workspace, dtype=float)
    if w.shape == (2, 3):
        w = np.repeat(w[None], n, axis=0)
    if w.shape != (n, 2, 3) or not np.all(np.isfinite(w)) or np.any(w[:, 0] > w[:, 1]):
        raise ValueError(f"workspace: a box [[x, y, z low], [x, y, z high]] (m) or one per driven robot, got "
                         f"{np.asarray(workspace).tolist()}")
    return w
