"""A random serial chain built with pinocchio in the test, and its primitives.

Independent of robots/: the controller tests only need forward kinematics and
frame Jacobians, which this builds from random joint placements.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from controller.dq import quaternion_from_matrix
from controller.primitives import (
    Point,
    Rotation,
    line_from_frame,
    point_jacobian,
    rotation_jacobian,
    segment_from_points,
)

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class ChainKinematics(NamedTuple):
    tip: Point
    rotation: Rotation
    shaft: object
    R: np.ndarray
    J6: np.ndarray


class RandomChain:
    """n-joint chain with random revolute/prismatic joints and random link offsets.

    The tool frame's z axis is the shaft; the shaft segment runs from
    ``shaft_back`` m behind the tip to the tip.
    """

    def __init__(self, n: int = 7, seed: int = 0, base: np.ndarray | None = None,
                 shaft_back: float = 0.15, prismatic: tuple[int, ...] = (2,)):
        rng = np.random.default_rng(seed)
        model = pin.Model()
        parent = 0
        for i in range(n):
            R = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
            p = rng.uniform(-0.15, 0.15, 3)
            if i == 0 and base is not None:
                p = p + base
            M = pin.SE3(R, p)
            joint = pin.JointModelPZ() if i in prismatic else pin.JointModelRZ()
            parent = model.addJoint(parent, joint, M, f"j{i}")
        tool = pin.SE3(pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-0.1, 0.1, 3))
        self.fid = model.addFrame(pin.Frame("tool", parent, 0, tool, pin.FrameType.OP_FRAME))
        self.model = model
        self.data = model.createData()
        self.n = n
        self.shaft_back = shaft_back
        self.q_min = -np.full(n, 2.5)
        self.q_max = np.full(n, 2.5)
        self.rng = rng

    def random_q(self, rng=None) -> np.ndarray:
        rng = rng or self.rng
        return rng.uniform(-1.5, 1.5, self.n)

    def frame(self, q):
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        pin.computeJointJacobians(self.model, self.data, q)
        M = self.data.oMf[self.fid]
        J6 = pin.getFrameJacobian(self.model, self.data, self.fid, LWA)
        return M.translation.copy(), M.rotation.copy(), J6.copy()

    def kinematics(self, q) -> ChainKinematics:
        t, R, J6 = self.frame(q)
        r = quaternion_from_matrix(R)
        z = R[:, 2]
        a_t = t - self.shaft_back * z
        a = Point(a_t, point_jacobian(t, J6, a_t))
        b = Point(t, J6[:3].copy())
        seg = segment_from_points(a, b)
        return ChainKinematics(b, Rotation(r, rotation_jacobian(r, J6)), seg, R, J6)

    def shaft_line(self, q):
        t, R, J6 = self.frame(q)
        return line_from_frame(t, R, J6, np.array([0.0, 0.0, 1.0]))


def integrate(chain: RandomChain, q: np.ndarray, q_dot: np.ndarray, dt: float) -> np.ndarray:
    """q + dt q_dot (all joints are 1-DOF revolute or prismatic)."""
    return q + dt * q_dot


def finite_difference(f, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of f (array-valued) with respect to q: columns per joint."""
    cols = []
    for i in range(len(q)):
        dq = np.zeros_like(q)
        dq[i] = h
        cols.append((np.asarray(f(q + dq)) - np.asarray(f(q - dq))) / (2 * h))
    return np.stack(cols, -1)


class Arm7(RandomChain):
    """A 7-DOF anthropomorphic arm (RZ RY RZ RY RZ RY RZ, 0.4 m links, 0.15 m tool).

    Away from singularities at ``q_home`` with the tool pointing down (-z world),
    the tip about 0.42 m in front of the base at 0.2 m height.
    """

    def __init__(self, base: np.ndarray | None = None, shaft_back: float = 0.15):
        model = pin.Model()
        offsets = [(0, 0, 0.3), (0, 0, 0), (0, 0, 0.4), (0, 0, 0), (0, 0, 0.4), (0, 0, 0), (0, 0, 0)]
        kinds = ["RZ", "RY", "RZ", "RY", "RZ", "RY", "RZ"]
        parent = 0
        for i, (o, kind) in enumerate(zip(offsets, kinds)):
            p = np.array(o, dtype=float)
            if i == 0 and base is not None:
                p = p + base
            joint = pin.JointModelRZ() if kind == "RZ" else pin.JointModelRY()
            parent = model.addJoint(parent, joint, pin.SE3(np.eye(3), p), f"j{i}")
        tool = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.15]))
        self.fid = model.addFrame(pin.Frame("tool", parent, 0, tool, pin.FrameType.OP_FRAME))
        self.model = model
        self.data = model.createData()
        self.n = 7
        self.shaft_back = shaft_back
        self.q_min = np.radians([-170, -120, -170, -150, -170, -120, -175])
        self.q_max = np.radians([170, 120, 170, 150, 170, 120, 175])
        self.qd_max = np.full(7, 2.0)
        self.q_home = np.array([0.0, 0.5, 0.0, 1.7, 0.0, np.pi - 2.2, 0.0])
        self.rng = np.random.default_rng(0)
