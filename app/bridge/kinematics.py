"""A robot's own kinematics for the dVRK's services and topics: FK, IK, the base frame, the Jacobians.

The same model the controller steps (``robots.Robot.kinematics``: the tool tip's pose and its
LOCAL_WORLD_ALIGNED Jacobian J6, [v; w] = J6 q_dot, world axes). The dVRK's ``local/`` topics and
``local/forward_kinematics`` are in the arm's base frame: p_local = R_b^T (p - p_b), r_local = r_b* r.
``body/jacobian`` is J6 with both blocks turned into the tool's axes (R_tip^T). IK is damped least
squares on the 6-vector error [p_goal - t; rotation vector of R_goal R^T] from the reference
joints, clipped to the joint limits; no solution within IK_STEPS is the dVRK's error reply
(result false and a message), never a NaN.
"""

from __future__ import annotations

import math

import numpy as np

from controller.dq import conj, qmul, quaternion_from_matrix, rotate, rotation_matrix

IK_STEPS = 200
IK_DAMPING = 1e-3  # lambda of J^T (J J^T + lambda^2 I)^-1
IK_TOLERANCE = (1e-6, 1e-6)  # m, rad: a solution
MAX_STEP = 0.2  # rad or m: the largest joint change of one iteration


def _wxyz(R) -> list[float]:
    r = np.asarray(quaternion_from_matrix(R), dtype=float)
    return (r if r[0] >= 0.0 else -r).tolist()


def fk(robot, q) -> tuple[list[float], list[float]]:
    """The tool tip's world position (m) and wxyz at joints ``q``."""
    k = robot.kinematics(np.asarray(q, dtype=float))
    return np.asarray(k.tip.t, dtype=float).tolist(), _wxyz(k.tip_R)


def to_base(robot, position, wxyz) -> tuple[list[float], list[float]]:
    """A world pose in the robot's base frame."""
    rb = np.asarray(robot.base_wxyz, dtype=float)
    p = rotate(conj(rb), np.asarray(position, dtype=float) - np.asarray(robot.base_position, dtype=float))
    r = qmul(conj(rb), np.asarray(wxyz, dtype=float))
    return np.asarray(p, dtype=float).tolist(), (r if r[0] >= 0.0 else -r).tolist()


def from_base(robot, position, wxyz) -> tuple[np.ndarray, np.ndarray]:
    """A pose in the robot's base frame, in the world."""
    rb = np.asarray(robot.base_wxyz, dtype=float)
    p = np.asarray(rotate(rb, np.asarray(position, dtype=float)), dtype=float) + robot.base_position
    return p, np.asarray(qmul(rb, np.asarray(wxyz, dtype=float)), dtype=float)


def jacobians(robot, q) -> tuple[np.ndarray, np.ndarray]:
    """(spatial, body) 6 x n tool Jacobians at ``q``: J6 in world axes, and in the tool's."""
    k = robot.kinematics(np.asarray(q, dtype=float))
    J6, Rt = np.asarray(k.J6_tip, dtype=float), np.asarray(k.tip_R, dtype=float).T
    return J6, np.vstack((Rt @ J6[:3], Rt @ J6[3:]))


def _rotation_vector(R) -> np.ndarray:
    r = np.asarray(quaternion_from_matrix(R), dtype=float)
    r = r if r[0] >= 0.0 else -r
    s = float(np.linalg.norm(r[1:]))
    return np.zeros(3) if s < 1e-15 else r[1:] / s * 2.0 * math.atan2(s, r[0])


def ik(robot, q0, position, wxyz) -> tuple[list[float], bool, str]:
    """Joints reaching the world pose from ``q0``: (q, True, "") or ([], False, why)."""
    q = np.clip(np.asarray(q0, dtype=float), robot.q_min, robot.q_max)
    goal_p, goal_R = np.asarray(position, dtype=float), rotation_matrix(np.asarray(wxyz, dtype=float))
    err = (math.inf, math.inf)
    for _ in range(IK_STEPS):
        k = robot.kinematics(q)
        e = np.concatenate((goal_p - np.asarray(k.tip.t), _rotation_vector(goal_R @ np.asarray(k.tip_R).T)))
        err = (float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:])))
        if err[0] <= IK_TOLERANCE[0] and err[1] <= IK_TOLERANCE[1]:
            return q.tolist(), True, ""
        J = np.asarray(k.J6_tip, dtype=float)
        dq = J.T @ np.linalg.solve(J @ J.T + IK_DAMPING ** 2 * np.eye(6), e)
        scale = float(np.max(np.abs(dq))) / MAX_STEP
        q = np.clip(q + (dq / scale if scale > 1.0 else dq), robot.q_min, robot.q_max)
    return [], False, (f"inverse_kinematics: no joint position within the joint limits reaches this pose from the "
                       f"reference jp (after {IK_STEPS} steps still {err[0]:.3g} m and {err[1]:.3g} rad away)")
