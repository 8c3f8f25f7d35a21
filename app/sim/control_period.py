"""One control period of a Session in one compiled call, and its period row.

``period`` runs the whole period of ``Session.step`` on flat arrays (no Python object is
touched):

    master side, before (``controller.master_side``): states, desired poses, jaws
    Problem (6) assembled and solved (``compiled.step_gi`` or ``daqp_native.step_daqp``)
    q <- q + dt q_dot  (q when the step failed: the robots hold still)
    kinematics of every robot at the new q (``robots._kernel.robot_kinematics``)
    master side, after: filtered velocities and the forces of eq. (7)

``write_row`` writes the period's row (``period.PeriodLayout``) from the same arrays. The
constraint part follows a ``plan`` (``row_plan``): per constraint of the scene, its kind of
report, its rows in the step and its limits.

Sessions whose robots the compiled kinematics does not cover, or whose solver is called
from Python, run the same master-side kernels around ``TeleopQP.step`` instead
(``Session._step_python``), so every path does the same arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from controller import layout as lay
from controller import master_side as ms
from controller import step_buffers as wsp
from controller.compiled import step_gi
from controller.daqp_native import step_daqp
from controller.qp import ACTIVE_TOL, GI
from controller.step_buffers import segment
from robots._kernel import _jit as jit
from robots._kernel import robot_kinematics

PLAN_KIND, PLAN_ENABLED, PLAN_START, PLAN_ROWS, PLAN_SQUARED, PLAN_SIGN, PLAN_D_SAFE, PLAN_COL, PLAN_N, \
    PLAN_LIMIT = range(10)
PLAN_COLS = 10
ROWS_REPORT, LIMITS_REPORT, UNMEASURED = 0.0, 1.0, 2.0
"""PLAN_KIND: a VFI's rows in the step, a robot's joint limits, or a VFI without rows now."""


@jit
def period(M, targets, q, blocks, fk, tips, robots, out, ws, structs, gains, joints, kinds, rows, settings,
           predict, remember, backend, present, jaw_rate, eta_f, eta_V):  # pragma: no cover - compiled
    """One control period (see the module docstring); ``fk``: each robot's tree table, ``tips``
    (p, 3) scratch. Returns (finite, the solver's exit code) as the QP's step does."""
    dt = settings[lay.DT]
    ms.update_states(M, targets, present)
    ms.desired_poses(M, targets, jaw_rate, dt)
    if backend == GI:
        finite, code = step_gi(out, ws, q, targets, blocks, robots, gains, joints, kinds, rows, settings, predict,
                               remember)
    else:
        finite, code = step_daqp(out, ws, structs, q, targets, blocks, robots, gains, joints, kinds, rows, settings,
                                 predict, remember)
    N = q.shape[0]
    q[:] = out[N:2 * N]
    for i in range(robots.shape[0]):
        n, c0, b0 = robots[i, lay.ROBOT_N], robots[i, lay.ROBOT_COL], robots[i, lay.ROBOT_BLOCK]
        robot_kinematics(q[c0:c0 + n], fk[i], blocks[b0:b0 + lay.VALUES + lay.ROWS * n])
        tips[i] = blocks[b0 + lay.TIP_T:b0 + lay.TIP_T + 3]
    ms.master_forces(M, targets, tips, dt, eta_f, eta_V)
    return finite, code


@jit
def write_row(row, head, q, q_dot, blocks, robots, targets, scripted, M, plan, limits, ws, D, ok):  # pragma: no cover
    """The period's row: ``head`` (the global fields), then per robot q, q_dot, tip pose and
    desired pose and ``scripted`` (p, 4: operating state, busy, homed, commanded), per master
    pose, force, clutch, stamp, state, jaw command, jaw and poses,
    per constraint enabled, distance, safe distance, violation and active (``period``), from
    the step's rows' D and its workspace ``ws`` (read only when the step was ``ok``)."""
    N = q.shape[0]
    o = head.shape[0]  # not HEAD: numba would keep a cached value of another module's constant
    row[:o] = head
    for i in range(robots.shape[0]):
        n, c0, b0 = robots[i, lay.ROBOT_N], robots[i, lay.ROBOT_COL], robots[i, lay.ROBOT_BLOCK]
        row[o:o + n] = q[c0:c0 + n]
        row[o + n:o + 2 * n] = q_dot[c0:c0 + n]
        o += 2 * n
        row[o:o + 7] = blocks[b0 + lay.TIP_T:b0 + lay.TIP_T + 7]  # tip position, then rotation (layout: R = T + 3)
        row[o + 7:o + 14] = targets[7 * i:7 * i + 7]
        row[o + 14:o + 18] = scripted[i]
        o += 18
    for k in range(M.shape[0]):
        r = M[k]
        row[o:o + 7] = r[ms.POS:ms.POS + 7]  # position, then wxyz
        row[o + 7:o + 10] = r[ms.FORCE:ms.FORCE + 3]
        row[o + 10] = r[ms.CLUTCH]
        row[o + 11] = r[ms.STAMP]
        row[o + 12] = r[ms.STATE]
        row[o + 13] = r[ms.JAW_CMD]
        row[o + 14] = r[ms.JAW]
        row[o + 15] = r[ms.POSES]
        o += 16
    for c in range(plan.shape[0]):
        _constraint_fields(row[o:o + 5], plan[c], q, limits, D, ws, ok, N)
        o += 5


@jit
def _constraint_fields(dst, pl, q, limits, D, ws, ok, N):  # pragma: no cover - compiled
    """(enabled, distance, safe distance, violation, active) of one constraint: the worst of
    its rows in this step (joint limits: the smallest margin, active at a limit; NaN distance
    without rows); active when one of its rows binds the solution (w - W q_dot <= ACTIVE_TOL)."""
    enabled = pl[PLAN_ENABLED]
    dst[0] = enabled
    if pl[PLAN_KIND] == LIMITS_REPORT:
        c0, n, L = int(pl[PLAN_COL]), int(pl[PLAN_N]), int(pl[PLAN_LIMIT])
        margin = np.inf
        for j in range(n):
            margin = min(margin, q[c0 + j] - limits[L + j, 0], limits[L + j, 1] - q[c0 + j])
        dst[1], dst[2], dst[3] = margin, 0.0, max(0.0, -margin)
        dst[4] = 1.0 if enabled != 0.0 and margin <= 0.0 else 0.0
        return
    if pl[PLAN_KIND] == UNMEASURED:
        dst[1], dst[2], dst[3], dst[4] = math.nan, pl[PLAN_D_SAFE], 0.0, 0.0
        return
    start, k, d_safe, sign = int(pl[PLAN_START]), int(pl[PLAN_ROWS]), pl[PLAN_D_SAFE], pl[PLAN_SIGN]
    worst_v, worst_d = -np.inf, math.nan
    for r in range(start, start + k):
        d = math.sqrt(max(D[r], 0.0)) if pl[PLAN_SQUARED] != 0.0 else D[r]
        v = -sign * (d_safe - d)
        if v > worst_v:
            worst_v, worst_d = v, d
    active = 0.0
    if ok:
        W, w, x = segment(ws, wsp.W), segment(ws, wsp.BU)[N:], segment(ws, wsp.X)
        for r in range(start, start + k):
            s = w[r]
            for j in range(N):
                s -= W[r * N + j] * x[j]
            if s <= ACTIVE_TOL:
                active = 1.0
    dst[1], dst[2], dst[3], dst[4] = worst_d, d_safe, max(worst_v, 0.0), active


def row_plan(scene, enabled: dict, built: dict, vfis: list, spans, offsets) -> tuple[np.ndarray, np.ndarray]:
    """(plan, limits) of ``write_row`` for the scene's constraints: ``spans`` the step's
    (``Program.spans``, in the order of ``vfis``; None before the first step: no VFI measured),
    ``offsets`` each robot's first column of q; limits stacks (q_min, q_max) of every
    joint-limits constraint."""
    index = {c.id: k for k, c in enumerate(vfis)}
    plan = np.zeros((len(scene.constraints), PLAN_COLS))
    lims: list[np.ndarray] = []
    at = 0
    for c, cs in enumerate(scene.constraints):
        p, b = plan[c], built[cs.id]
        p[PLAN_ENABLED] = 1.0 if enabled[cs.id] else 0.0
        k = index.get(cs.id)
        if k is None:  # joint limits of robot i
            i = scene.robot_index(cs.robots[0])
            p[PLAN_KIND], p[PLAN_COL], p[PLAN_N], p[PLAN_LIMIT] = LIMITS_REPORT, offsets[i], len(b.q_min), at
            lims.append(np.column_stack([b.q_min, b.q_max]))
            at += len(b.q_min)
            continue
        span = None if spans is None else spans[k]
        p[PLAN_D_SAFE] = b.d_safe
        if span is None or not span.enabled or span.rows == 0:
            p[PLAN_KIND] = UNMEASURED
            continue
        p[PLAN_KIND], p[PLAN_START], p[PLAN_ROWS] = ROWS_REPORT, span.start, span.rows
        p[PLAN_SQUARED], p[PLAN_SIGN], p[PLAN_D_SAFE] = 1.0 if span.squared else 0.0, span.sign, span.d_safe
    limits = np.concatenate(lims) if lims else np.zeros((0, 2))
    return plan, np.ascontiguousarray(limits)
