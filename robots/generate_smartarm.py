"""Generate ``robots/smartarm.urdf``: a SmartArm-style redundant arm for the infant scene.

Run ``python -m robots.generate_smartarm`` (writes the file next to this module) or
``python -m robots.generate_smartarm OUT.urdf``.

Kinematics: the Denso VS050 modified-DH table (Denso's data sheet, as the paper's SmartArm uses it; mm there,
metres here; limits in degrees there, radians here), one URDF joint per row with
origin RotX(alpha) TransX(a) RotZ(theta) TransZ(d) and axis 0 0 1; at q = 0 the
flange (frame 6) is at (-0.010, 0, 0.920) m with z6 up. On the flange, along z6:

* forceps holder 0.040 m, then a 3 mm (diameter) shaft 0.150 m long;
* ``forceps_pitch`` about x at 0.190 m, ``forceps_yaw`` about y 0.004 m further
  (the 2-DOF wrist, +-pi/2 each), tool tip 0.008 m beyond the yaw axis;
* display-only ``grasp`` (0 .. 1.0 rad opening) on an empty leaf link, with two
  jaws mimicking it by +-1/2 about the yaw axis.

Velocity limits (chosen, not from a data sheet): joints 1-3 3.0 rad/s, joints 4-6
4.0 rad/s, forceps wrist 3.0 rad/s, grasp 2.0 rad/s.

Visuals are primitives only, laid out in world coordinates at q = 0 and mapped into
each link frame (VS050 links), or given directly in the flange frame (forceps).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .urdf_writer import (
    Visual,
    box_at,
    cylinder_between,
    joint_xml,
    link_xml,
    mdh_fixed,
    robot_xml,
    sphere_at,
    trans,
    write_main,
)

PI = math.pi
URDF_PATH = Path(__file__).with_name("smartarm.urdf")
MM = 1e-3
DEG = PI / 180.0

# name, alpha (rad), a (m), d (m), theta offset (rad), (lower, upper) rad, velocity rad/s
DH: tuple[tuple[str, float, float, float, float, tuple[float, float], float], ...] = (
    ("joint1", 0.0, 0.0, 345 * MM, 0.0, (-170 * DEG, 170 * DEG), 3.0),
    ("joint2", -PI / 2, 0.0, 0.0, -PI / 2, (-120 * DEG, 120 * DEG), 3.0),
    ("joint3", 0.0, 250 * MM, 0.0, -PI / 2, (-120 * DEG, 151 * DEG), 3.0),
    ("joint4", -PI / 2, 10 * MM, 255 * MM, 0.0, (-270 * DEG, 270 * DEG), 4.0),
    ("joint5", PI / 2, 0.0, 0.0, 0.0, (-120 * DEG, 120 * DEG), 4.0),
    ("joint6", -PI / 2, 0.0, 70 * MM, 0.0, (-360 * DEG, 360 * DEG), 4.0),
)
HOLDER_LENGTH = 0.040  # m, flange to shaft start
SHAFT_LENGTH = 0.150  # m
SHAFT_RADIUS = 0.0015  # 3 mm forceps
PITCH_TO_YAW = 0.004  # m
YAW_TO_TIP = 0.008  # m
WRIST_LIMITS = (-PI / 2, PI / 2)
GRASP_LIMITS = (0.0, 1.0)
SHAFT_ENDS = (HOLDER_LENGTH, HOLDER_LENGTH + SHAFT_LENGTH)  # along z of forceps_base_link

LINKS = ("base_link",) + tuple(f"link{i}" for i in range(1, 7))

MATERIALS = {
    "robot": (0.93, 0.93, 0.91, 1.0),
    "joint": (0.45, 0.47, 0.52, 1.0),
    "flange": (0.30, 0.30, 0.32, 1.0),
    "holder": (0.20, 0.32, 0.55, 1.0),
    "steel": (0.72, 0.73, 0.76, 1.0),
    "jaw": (0.85, 0.70, 0.30, 1.0),
}


def fixed_transforms() -> list[np.ndarray]:
    """The six URDF joint origins T_{i-1,i} (4 x 4) from the DH table."""
    return [mdh_fixed(alpha, a, theta, d) for _, alpha, a, d, theta, _, _ in DH]


def _in_link(visual: Visual, pose: np.ndarray) -> Visual:
    return Visual(visual.kind, visual.dims, np.linalg.inv(pose) @ visual.T, visual.material)


def _arm_visuals() -> dict[str, list[Visual]]:
    """VS050 link visuals, designed in world coordinates at q = 0 (arm straight up)."""
    x4 = -0.010
    world = {
        "base_link": [
            cylinder_between((0, 0, 0), (0, 0, 0.015), 0.10, "joint"),
            cylinder_between((0, 0, 0.015), (0, 0, 0.20), 0.070, "robot"),
        ],
        "link1": [
            cylinder_between((0, 0, 0.20), (0, 0, 0.30), 0.062, "robot"),
            cylinder_between((0, -0.075, 0.345), (0, 0.075, 0.345), 0.058, "joint"),
        ],
        "link2": [
            box_at((0, 0.0, 0.47), (0.08, 0.07, 0.25), "robot"),
        ],
        "link3": [
            cylinder_between((0, -0.055, 0.595), (0, 0.055, 0.595), 0.045, "joint"),
            cylinder_between((x4, 0, 0.595), (x4, 0, 0.70), 0.040, "robot"),
        ],
        "link4": [
            cylinder_between((x4, 0, 0.70), (x4, 0, 0.82), 0.035, "robot"),
        ],
        "link5": [
            cylinder_between((x4, -0.04, 0.85), (x4, 0.04, 0.85), 0.034, "joint"),
            cylinder_between((x4, 0, 0.85), (x4, 0, 0.90), 0.028, "robot"),
        ],
        "link6": [
            cylinder_between((x4, 0, 0.90), (x4, 0, 0.92), 0.022, "flange"),
        ],
    }
    poses = [np.eye(4)]
    for T in fixed_transforms():
        poses.append(poses[-1] @ T)
    pose_of = dict(zip(LINKS, poses))
    return {name: [_in_link(v, pose_of[name]) for v in vs] for name, vs in world.items()}


def smartarm_urdf() -> str:
    """The SmartArm-style URDF document text (deterministic)."""
    vis = _arm_visuals()
    parts = [link_xml("base_link", vis["base_link"])]
    parent = "base_link"
    for (name, *_, limits, vel), T in zip(DH, fixed_transforms()):
        child = f"link{name[-1]}"
        parts.append(link_xml(child, vis[child]))
        parts.append(joint_xml(name, "revolute", parent, child, T, limits, vel))
        parent = child
    z_wrist = HOLDER_LENGTH + SHAFT_LENGTH
    parts.append(
        link_xml(
            "forceps_base_link",
            [
                cylinder_between((0, 0, 0), (0, 0, HOLDER_LENGTH), 0.016, "holder"),
                cylinder_between((0, 0, HOLDER_LENGTH), (0, 0, z_wrist - 0.0015), SHAFT_RADIUS, "steel"),
            ],
        )
    )
    parts.append(joint_xml("forceps_mount", "fixed", "link6", "forceps_base_link", np.eye(4)))
    parts.append(
        link_xml(
            "forceps_pitch_link",
            [
                cylinder_between((-0.0015, 0, 0), (0.0015, 0, 0), 0.0014, "steel"),
                cylinder_between((0, 0, 0), (0, 0, PITCH_TO_YAW), 0.0012, "steel"),
            ],
        )
    )
    parts.append(
        joint_xml(
            "forceps_pitch", "revolute", "forceps_base_link", "forceps_pitch_link", trans(0, 0, z_wrist),
            WRIST_LIMITS, 3.0, axis=(1.0, 0.0, 0.0),
        )
    )
    parts.append(link_xml("forceps_yaw_link", [sphere_at((0, 0, 0), 0.0013, "steel")]))
    parts.append(
        joint_xml(
            "forceps_yaw", "revolute", "forceps_pitch_link", "forceps_yaw_link", trans(0, 0, PITCH_TO_YAW),
            WRIST_LIMITS, 3.0, axis=(0.0, 1.0, 0.0),
        )
    )
    parts.append(link_xml("forceps_tip_link"))
    parts.append(joint_xml("forceps_tip_joint", "fixed", "forceps_yaw_link", "forceps_tip_link",
                           trans(0, 0, YAW_TO_TIP)))
    parts.append(link_xml("grasp_link"))
    parts.append(
        joint_xml("grasp", "revolute", "forceps_yaw_link", "grasp_link", np.eye(4), GRASP_LIMITS, 2.0,
                  axis=(0.0, 1.0, 0.0))
    )
    for k, mult, side in ((1, 0.5, 1.0), (2, -0.5, -1.0)):
        lo, hi = sorted((mult * GRASP_LIMITS[0], mult * GRASP_LIMITS[1]))
        jaw = box_at((side * 0.0004, 0, YAW_TO_TIP / 2), (0.0008, 0.002, YAW_TO_TIP), "jaw")
        parts.append(link_xml(f"grasp_{k}_link", [jaw]))
        parts.append(
            joint_xml(
                f"grasp_{k}_joint", "revolute", "forceps_yaw_link", f"grasp_{k}_link", np.eye(4), (lo, hi), 1.0,
                mimic=("grasp", mult), axis=(0.0, 1.0, 0.0),
            )
        )
    comment = (
        "SmartArm-style arm: Denso VS050 (modified DH) + 3 mm wristed forceps; "
        "generated by robots/generate_smartarm.py; do not edit"
    )
    return robot_xml("smartarm", comment, MATERIALS, parts)


def main(argv: list[str] | None = None) -> None:
    """Write the URDF to argv[0] or to robots/smartarm.urdf."""
    write_main(smartarm_urdf, URDF_PATH, argv)


if __name__ == "__main__":
    main()
