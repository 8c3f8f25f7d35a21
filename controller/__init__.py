"""The math of vfi-teleop: dual quaternions, primitives, VFIs, Problem (6), impedance.

Pure functions and small classes over numpy arrays: no I/O, threads or UI.
"""

from .constraints import (
    VFI,
    ConstraintReport,
    Cuboid,
    JointLimits,
    LineToPoint,
    PointToPlane,
    PointToPoint,
    ShaftToShaft,
    TipToTip,
)
from .follow import FOLLOW_STATES, FollowMachine
from .primitives import Line, Plane, Point, Rotation, Segment
from .qp import QPParameters, StepResult, Target, TeleopQP
from .teleop import CartesianImpedance, MasterSlaveMapping, normalize_quaternion

__all__ = [
    "VFI", "ConstraintReport", "Cuboid", "JointLimits", "LineToPoint", "PointToPlane",
    "PointToPoint", "ShaftToShaft", "TipToTip", "Line", "Plane", "Point", "Rotation",
    "Segment", "QPParameters", "StepResult", "Target", "TeleopQP", "CartesianImpedance",
    "MasterSlaveMapping", "normalize_quaternion", "FOLLOW_STATES", "FollowMachine",
]
