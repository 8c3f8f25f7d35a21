"""Factories for the two robots of the paper's experiments (URDFs next to this file).

* ``psm``: dVRK PSM (Classic) + Large Needle Driver, 6 QP joints (outer yaw, outer
  pitch, insertion, outer roll, wrist pitch, wrist yaw), display joint ``jaw``. The
  model origin is the RCM. Shaft: z of ``outer_roll_link`` (frame 4, origin on the
  wrist-pitch axis), from 0.2 m behind the wrist-pitch axis to it. Tip:
  ``tool_tip_link`` (10.2 mm beyond the wrist-yaw axis).
* ``smartarm``: Denso VS050 + 3 mm wristed forceps, 8 QP joints (joint1..joint6,
  forceps_pitch, forceps_yaw; the last two are forceps joints), display joint
  ``grasp``. Shaft: z of ``forceps_base_link`` (the flange) from 0.040 m to 0.190 m
  (the wrist-pitch axis). Tip: ``forceps_tip_link``. At ``q_home`` the forceps points
  straight down (-z) with the tip 0.40 m in front of the base (+x) and 0.15 m above
  its floor.

``base`` is (position m, wxyz) of the model origin in the world, or None (identity).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from .generate_psm import SHAFT_ENDS as PSM_SHAFT_ENDS
from .generate_smartarm import SHAFT_ENDS as SMARTARM_SHAFT_ENDS
from .robot import Robot

HERE = Path(__file__).parent
PSM_URDF = HERE / "psm.urdf"
SMARTARM_URDF = HERE / "smartarm.urdf"

PSM_Q_HOME = (0.0, 0.0, 0.12, 0.0, 0.0, 0.0)
"""Centred, 0.12 m inserted (wrist-pitch axis 0.1044 m beyond the RCM)."""

SMARTARM_Q_HOME = (0.0, 0.74, 1.305, 0.0, 1.0966, 0.0, 0.0, 0.0)
"""joint2 + joint3 + joint5 = 3.1416 ~ pi (forceps vertical, 7e-6 rad off); tip at (0.400, 0, 0.150) m."""


def psm(name: str = "psm", base: tuple[Sequence[float], Sequence[float]] | None = None) -> Robot:
    """The dVRK PSM with a Large Needle Driver."""
    return Robot.from_urdf(
        PSM_URDF,
        tip_frame="tool_tip_link",
        shaft_frame="outer_roll_link",
        shaft_axis="z",
        shaft_ends=PSM_SHAFT_ENDS,
        q_home=PSM_Q_HOME,
        display_joints=("jaw",),
        name=name,
        base=base,
    )


def smartarm(name: str = "smartarm", base: tuple[Sequence[float], Sequence[float]] | None = None) -> Robot:
    """The SmartArm-style VS050 arm with a 2-DOF-wrist 3 mm forceps."""
    return Robot.from_urdf(
        SMARTARM_URDF,
        tip_frame="forceps_tip_link",
        shaft_frame="forceps_base_link",
        shaft_axis="z",
        shaft_ends=SMARTARM_SHAFT_ENDS,
        q_home=SMARTARM_Q_HOME,
        forceps_joints=("forceps_pitch", "forceps_yaw"),
        display_joints=("grasp",),
        name=name,
        base=base,
    )
