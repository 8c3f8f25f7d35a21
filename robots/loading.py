"""Checked loading of a URDF into a pinocchio model and a yourdfpy URDF.

Everything here runs once, at construction; the per-step path is in ``robot.py``.
Errors are ``RobotModelError`` (a ``ValueError``) whose message names the file,
the frame or the joint and says what is allowed.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
import yourdfpy


class RobotModelError(ValueError):
    """A robot description (URDF file or its declaration) is unusable."""


AXES = {
    "x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0),
}


def read_urdf_xml(path: Path) -> ET.Element:
    """Parse the file as XML with a ``<robot>`` root, or raise a clear error."""
    if not path.is_file():
        raise RobotModelError(f"URDF file not found: {path} (give the path of an existing .urdf file)")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise RobotModelError(f"malformed URDF {path}: XML error: {exc}") from exc
    if root.tag != "robot":
        raise RobotModelError(f"malformed URDF {path}: root element is <{root.tag}>, expected <robot>")
    return root


def urdf_joints(path: Path, root: ET.Element) -> dict[str, tuple[str, str | None]]:
    """joint name -> (type, mimicked joint or None) from the URDF XML."""
    out: dict[str, tuple[str, str | None]] = {}
    for j in root.iter("joint"):
        if j.get("name") is None or j.get("type") is None:
            raise RobotModelError(f"malformed URDF {path}: a <joint> lacks its name or type attribute")
        mimic = j.find("mimic")
        out[j.get("name")] = (j.get("type"), None if mimic is None else mimic.get("joint"))
    return out


def load_models(
    path: Path, display_joints: Sequence[str]
) -> tuple[pin.Model, pin.Model, yourdfpy.URDF, dict[str, tuple[str, str | None]]]:
    """Full pinocchio model, reduced (QP-only) model, yourdfpy URDF and the joint table.

    The reduced model locks the display-only joints and the joints that mimic them
    (at 0); what remains must be 1-dof revolute or prismatic joints with limits.
    """
    root = read_urdf_xml(path)
    joints = urdf_joints(path, root)
    movable = {k: v for k, v in joints.items() if v[0] != "fixed"}
    for dj in display_joints:
        if dj not in movable:
            raise RobotModelError(
                f"display joint {dj!r} is not a movable joint of {path}; movable joints: {sorted(movable)}"
            )
    locked = set(display_joints)
    for name, (kind, mimic) in movable.items():
        if mimic is None:
            continue
        if mimic in locked or mimic not in movable:
            locked.add(name)
        else:
            raise RobotModelError(
                f"joint {name!r} of {path} mimics QP joint {mimic!r}: mimic joints are only supported "
                f"for display joints {sorted(display_joints)}"
            )
    try:
        full = pin.buildModelFromUrdf(str(path))
        visual = yourdfpy.URDF.load(str(path), load_meshes=False)
    except Exception as exc:  # pinocchio/urdfdom and yourdfpy raise assorted types
        raise RobotModelError(f"malformed URDF {path}: {type(exc).__name__}: {exc}") from exc
    lock_ids = [full.getJointId(j) for j in sorted(locked)]
    reduced = pin.buildReducedModel(full, lock_ids, pin.neutral(full)) if lock_ids else full
    for jid in range(1, reduced.njoints):
        name = reduced.names[jid]
        kind = joints.get(name, ("?", None))[0]
        if reduced.joints[jid].nq != 1 or kind not in ("revolute", "prismatic"):
            raise RobotModelError(
                f"joint {name!r} of {path} is {kind}: QP joints must be revolute or prismatic with limits; "
                f"list it in display_joints to keep it out of the QP"
            )
    if reduced.nq == 0:
        raise RobotModelError(f"{path} has no movable joints outside display_joints {list(display_joints)}")
    return full, reduced, visual, joints


def frame_id(model: pin.Model, path: Path, name: str, role: str) -> int:
    """Id of a frame (link or joint name) or a clear error listing the link frames."""
    if not model.existFrame(name):
        links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        raise RobotModelError(f"unknown {role} frame {name!r} in {path}; available link frames: {links}")
    return model.getFrameId(name)


def unit_axis(axis: str | Sequence[float], path: Path) -> np.ndarray:
    """A unit 3-vector from 'x', '-z', ... or three numbers."""
    if isinstance(axis, str):
        if axis not in AXES:
            raise RobotModelError(f"shaft_axis {axis!r} for {path}: use one of {list(AXES)} or three numbers")
        return np.array(AXES[axis])
    v = np.asarray(axis, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-9:
        raise RobotModelError(f"shaft_axis {axis!r} for {path}: need a non-zero finite 3-vector")
    return v / np.linalg.norm(v)


def check_home(q_home: Sequence[float] | None, names: Sequence[str], q_min: np.ndarray, q_max: np.ndarray,
               path: Path) -> np.ndarray:
    """The home configuration, checked for length and limits (default: 0, or mid-range
    for joints whose range excludes 0)."""
    n = len(names)
    if q_home is None:
        mid = 0.5 * (q_min + q_max)
        return np.where((q_min < 0.0) & (0.0 < q_max), 0.0, mid)
    q = np.asarray(q_home, dtype=float).reshape(-1)
    if q.shape != (n,):
        raise RobotModelError(
            f"q_home for {path} has {q.size} values; expected {n}, one per QP joint in order {list(names)}"
        )
    for name, v, lo, hi in zip(names, q, q_min, q_max):
        if not (math.isfinite(v) and lo <= v <= hi):
            raise RobotModelError(
                f"q_home for {path}: joint {name!r} = {v:g} is outside its limits [{lo:g}, {hi:g}]"
            )
    return q
