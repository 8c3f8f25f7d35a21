"""Generate ``robots/psm.urdf``: dVRK PSM (Classic), Large Needle Driver, from its DH table.

Run ``python -m robots.generate_psm`` (writes the file next to this module) or
``python -m robots.generate_psm OUT.urdf``.

Kinematics: Craig's modified DH of the dVRK PSM (sawIntuitiveResearchKit's kinematics files),
one URDF joint per row, origin = RotX(alpha) TransX(a) RotZ(offset) TransZ(d) (the
prismatic row's offset is a length and goes into d), axis 0 0 1. Frame 0 is the
remote centre of motion (RCM); at q = 0 the shaft points along -z0, so z0 is "up"
out of the patient. Tool tip after frame 6: rotation rows [[0,-1,0],[0,0,1],[-1,0,0]]
and 10.2 mm along y6 (the jaw direction; value of the dVRK LND tool-tip offset).

Display-only: ``jaw`` (the jaw opening angle, -0.698 .. 1.396 rad) drives an empty
leaf link; ``jaw_1_joint`` / ``jaw_2_joint`` mimic it with multipliers +-1/2 so each
jaw turns half the opening about the wrist-yaw axis.

Visuals are primitives only (no meshes): 8 mm instrument shaft, wrist clevis, two
jaws, instrument backend, insertion carriage and rail, a parallelogram outline, the
yaw drive and a mount stub. They are laid out in frame-0 coordinates at q = 0 and
mapped into each link frame.

Velocity limits (chosen, not from a data sheet): outer yaw / pitch 2.0 rad/s,
insertion 0.15 m/s, roll and wrist 3.0 rad/s, jaw 2.0 rad/s.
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
    write_main,
)

PI = math.pi
URDF_PATH = Path(__file__).with_name("psm.urdf")

# name, type, alpha, a, d, offset, (lower, upper), velocity  (m, rad, rad/s or m/s)
DH: tuple[tuple[str, str, float, float, float, float, tuple[float, float], float], ...] = (
    ("outer_yaw", "revolute", PI / 2, 0.0, 0.0, PI / 2, (-1.588, 1.588), 2.0),
    ("outer_pitch", "revolute", -PI / 2, 0.0, 0.0, -PI / 2, (-0.925, 0.925), 2.0),
    ("outer_insertion", "prismatic", PI / 2, 0.0, 0.0, -0.4318, (0.0, 0.24), 0.15),
    ("outer_roll", "revolute", 0.0, 0.0, 0.4162, 0.0, (-4.538, 4.538), 3.0),
    ("outer_wrist_pitch", "revolute", -PI / 2, 0.0, 0.0, -PI / 2, (-1.396, 1.396), 3.0),
    ("outer_wrist_yaw", "revolute", -PI / 2, 0.0091, 0.0, -PI / 2, (-1.396, 1.396), 3.0),
)
JAW_LIMITS = (-0.698, 1.396)
TIP_ROTATION = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
TIP_OFFSET = np.array([0.0, 0.0102, 0.0])  # m, in frame 6
SHAFT_RADIUS = 0.004  # 8 mm instrument shaft
SHAFT_ENDS = (-0.2, 0.0)  # m along z4 from the wrist-pitch axis point (frame 4 origin)

LINKS = ("base_link",) + tuple(f"{row[0]}_link" for row in DH)

MATERIALS = {
    "mount": (0.25, 0.25, 0.28, 1.0),
    "arm": (0.62, 0.68, 0.78, 1.0),
    "carriage": (0.30, 0.42, 0.62, 1.0),
    "backend": (0.92, 0.92, 0.90, 1.0),
    "shaft": (0.08, 0.08, 0.09, 1.0),
    "wrist": (0.55, 0.56, 0.60, 1.0),
    "jaw": (0.82, 0.83, 0.86, 1.0),
}


def fixed_transforms() -> list[np.ndarray]:
    """The six URDF joint origins T_{i-1,i} (4 x 4) from the DH table."""
    out = []
    for _, kind, alpha, a, d, offset, _, _ in DH:
        if kind == "prismatic":
            out.append(mdh_fixed(alpha, a, 0.0, d + offset))
        else:
            out.append(mdh_fixed(alpha, a, offset, d))
    return out


def _link_poses_at_zero() -> list[np.ndarray]:
    """World (frame 0) pose of each link frame 0..6 at q = 0."""
    poses = [np.eye(4)]
    for T in fixed_transforms():
        poses.append(poses[-1] @ T)
    return poses


def _in_link(visual: Visual, pose: np.ndarray) -> Visual:
    """Re-express a visual laid out in frame-0 coordinates in a link frame."""
    return Visual(visual.kind, visual.dims, np.linalg.inv(pose) @ visual.T, visual.material)


def _visuals() -> dict[str, list[Visual]]:
    """Primitive visuals per link, designed in frame 0 at q = 0 (z up, shaft down the z axis)."""
    z3 = 0.4318  # frame 3 origin (instrument backend) above the RCM at q3 = 0
    world = {
        "base_link": [
            box_at((0.0, 0.60, 0.0), (0.10, 0.10, 0.10), "mount"),
            cylinder_between((0.0, 0.60, 0.05), (0.0, 0.60, 0.45), 0.03, "mount"),
        ],
        "outer_yaw_link": [
            cylinder_between((0.0, 0.42, 0.0), (0.0, 0.55, 0.0), 0.035, "arm"),
            cylinder_between((0.0, 0.47, 0.0), (0.0, 0.47, 0.30), 0.025, "arm"),
            cylinder_between((-0.04, 0.43, 0.28), (0.04, 0.43, 0.28), 0.03, "arm"),
        ],
        "outer_pitch_link": [
            # parallelogram outline: two bars and the back link, plus the insertion rail
            cylinder_between((0.0, 0.07, 0.72), (0.0, 0.40, 0.47), 0.015, "arm"),
            cylinder_between((0.0, 0.07, 0.36), (0.0, 0.40, 0.11), 0.015, "arm"),
            cylinder_between((0.0, 0.40, 0.11), (0.0, 0.40, 0.47), 0.015, "arm"),
            box_at((0.0, 0.07, 0.45), (0.03, 0.025, 0.56), "carriage"),
        ],
        "outer_insertion_link": [
            box_at((0.0, 0.045, z3 + 0.04), (0.05, 0.035, 0.10), "carriage"),
        ],
        "outer_roll_link": [
            box_at((0.0, 0.0, z3 + 0.035), (0.045, 0.045, 0.07), "backend"),
            cylinder_between((0.0, 0.0, z3), (0.0, 0.0, 0.0156 + 0.004), SHAFT_RADIUS, "shaft"),
        ],
        "outer_wrist_pitch_link": [
            sphere_at((0.0, 0.0, 0.0156), 0.0035, "wrist"),
            cylinder_between((-0.004, 0.0, 0.0156), (0.004, 0.0, 0.0156), 0.0025, "wrist"),
            cylinder_between((0.0, 0.0, 0.0156), (0.0, 0.0, 0.0065), 0.002, "wrist"),
        ],
        "outer_wrist_yaw_link": [
            cylinder_between((0.0, -0.0035, 0.0065), (0.0, 0.0035, 0.0065), 0.002, "wrist"),
        ],
    }
    poses = dict(zip(LINKS, _link_poses_at_zero()))
    out = {name: [_in_link(v, poses[name]) for v in vs] for name, vs in world.items()}
    # jaws, in the jaw link frames (= frame 6 turned about z6): along y6, split in x6
    out["jaw_1_link"] = [box_at((-0.00075, 0.0051, 0.0), (0.0015, 0.0102, 0.004), "jaw")]
    out["jaw_2_link"] = [box_at((0.00075, 0.0051, 0.0), (0.0015, 0.0102, 0.004), "jaw")]
    return out


def psm_urdf() -> str:
    """The PSM URDF document text (deterministic)."""
    vis = _visuals()
    parts = [link_xml("base_link", vis["base_link"])]
    parent = "base_link"
    for (name, kind, *_, limits, vel), T in zip(DH, fixed_transforms()):
        child = f"{name}_link"
        parts.append(link_xml(child, vis.get(child, [])))
        parts.append(joint_xml(name, kind, parent, child, T, limits, vel))
        parent = child
    tip = np.eye(4)
    tip[:3, :3] = TIP_ROTATION
    tip[:3, 3] = TIP_OFFSET
    parts.append(link_xml("tool_tip_link"))
    parts.append(joint_xml("tool_tip_joint", "fixed", parent, "tool_tip_link", tip))
    parts.append(link_xml("jaw_link"))
    parts.append(joint_xml("jaw", "revolute", parent, "jaw_link", np.eye(4), JAW_LIMITS, 2.0))
    for k, mult in ((1, 0.5), (2, -0.5)):
        lo, hi = sorted((mult * JAW_LIMITS[0], mult * JAW_LIMITS[1]))
        parts.append(link_xml(f"jaw_{k}_link", vis[f"jaw_{k}_link"]))
        parts.append(
            joint_xml(f"jaw_{k}_joint", "revolute", parent, f"jaw_{k}_link", np.eye(4), (lo, hi), 1.0,
                      mimic=("jaw", mult))
        )
    comment = ("dVRK PSM (Classic) + Large Needle Driver; generated by robots/generate_psm.py "
               "from the modified-DH table; do not edit")
    return robot_xml("psm", comment, MATERIALS, parts)


def main(argv: list[str] | None = None) -> None:
    """Write the URDF to argv[0] or to robots/psm.urdf."""
    write_main(psm_urdf, URDF_PATH, argv)


if __name__ == "__main__":
    main()
