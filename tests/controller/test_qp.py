"""Problem (6) in closed loop: beta split, switching rotation error, VFI discretization, failures."""

from __future__ import annotations

import numpy as np
import pytest

from controller import (
    JointLimits,
    LineToPoint,
    PointToPlane,
    QPParameters,
    Target,
    TeleopQP,
    TipToTip,
)
from controller.dq import qmul
from controller.tasks import switching_rotation_error

from .chain import Arm7


def axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def rotation_angle(r, r_d):
    """Angle (rad) between two orientations, whatever their quaternion signs."""
    return 2 * np.arccos(min(1.0, abs(float(r @ r_d))))


def run(qp, arms, qs, targets, steps):
    """Integrate q += dt q_dot; return the final q's, kinematics and last result."""
    dt = qp.params.dt
    for _ in range(steps):
        kins = [a.kinematics(q) for a, q in zip(arms, qs)]
        res = qp.step(qs, kins, targets)
        assert res.ok, res.status
        qs = [q + dt * qd for q, qd in zip(qs, res.q_dot)]
    return qs, [a.kinematics(q) for a, q in zip(arms, qs)], res


@pytest.mark.parametrize("beta", [0.5, 0.99, 0.01])
def test_beta_splits_the_tracking_error_between_two_robots_pushed_together(beta):
    """Table I note: 10 mm of demanded overlap gives (1 - beta) 10 mm and beta 10 mm of error."""
    left = Arm7(base=np.array([0.0, -0.1, 0.0]))
    right = Arm7(base=np.array([0.0, 0.1, 0.0]))
    arms = [left, right]
    qs = [left.q_home.copy(), right.q_home.copy()]
    k = [a.kinematics(q) for a, q in zip(arms, qs)]
    d_safe = 0.02
    overlap = 0.010
    mid = 0.5 * (k[0].tip.t + k[1].tip.t)
    u = np.array([0.0, 1.0, 0.0])  # from left tip to right tip
    gap = d_safe - overlap  # the targets' distance: 10 mm closer than allowed
    targets = [
        Target(mid - 0.5 * gap * u, k[0].rotation.r),
        Target(mid + 0.5 * gap * u, k[1].rotation.r),
    ]
    c = TipToTip("tips", 0, 1, d_safe)
    qp = TeleopQP(
        [7, 7], [np.full(7, 0.01)] * 2, [None, None], [c],
        QPParameters(alpha=0.99, beta=beta, eta=50.0, eta_d=10.0, dt=1e-3),
    )
    qs, kins, res = run(qp, arms, qs, targets, 3000)
    e_left = np.linalg.norm(kins[0].tip.t - targets[0].t_d)
    e_right = np.linalg.norm(kins[1].tip.t - targets[1].t_d)
    assert np.linalg.norm(kins[0].tip.t - kins[1].tip.t) == pytest.approx(d_safe, abs=1e-7)
    assert e_left == pytest.approx((1 - beta) * overlap, rel=0.05)
    assert e_right == pytest.approx(beta * overlap, rel=0.05)
    assert e_left + e_right == pytest.approx(overlap, rel=1e-3)


def test_switching_error_is_zero_for_the_antipodal_quaternion():
    r = axis_angle([0.3, -0.2, 0.9], 0.7)
    np.testing.assert_allclose(switching_rotation_error(r, -r), 0.0, atol=1e-15)
    np.testing.assert_allclose(switching_rotation_error(r, r), 0.0, atol=1e-15)
    # the unswitched error r* r_d - 1 would be -2 for r_d = -r
    assert qmul(r * [1, -1, -1, -1], -r)[0] - 1 == pytest.approx(-2.0)


def test_antipodal_rotation_target_gives_zero_motion():
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    qp = TeleopQP([7], [np.full(7, 0.01)], [None], [], QPParameters(alpha=0.5, eta=50.0))
    res = qp.step([q], [k], [Target(k.tip.t, -k.rotation.r)])
    assert res.ok
    np.testing.assert_allclose(res.q_dot[0], 0.0, atol=1e-9)


def test_rotation_converges_from_179_degrees():
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    r_d = qmul(k.rotation.r, axis_angle([0, 0, 1], np.radians(179.0)))  # about the tool axis
    assert np.degrees(rotation_angle(k.rotation.r, r_d)) == pytest.approx(179.0)
    qp = TeleopQP([7], [np.full(7, 0.01)], [None], [], QPParameters(alpha=0.5, eta=20.0, dt=2e-3))
    _, kins, _ = run(qp, [arm], [q], [Target(k.tip.t, r_d)], 1500)
    assert np.degrees(rotation_angle(kins[0].rotation.r, r_d)) < 0.05
    assert np.linalg.norm(kins[0].tip.t - k.tip.t) < 1e-4


def triangle_wave(t, speed=0.05, amplitude=0.025):
    """Position (m) moving back and forth over [-amplitude, amplitude] at ``speed`` (m/s)."""
    period = 4 * amplitude / speed
    ph = (t % period) * speed
    return (ph if ph < 2 * amplitude else 4 * amplitude - ph) - amplitude


def slide_against(constraint_kind, discretization):
    """1 kHz for 5 s, eta_d = 10/s: target 5 mm past the boundary, sliding at 50 mm/s.

    Returns (max violation (m), smallest joint-limit margin, final distance).
    """
    arm = Arm7()
    q = arm.q_home.copy()
    k0 = arm.kinematics(q)
    t0, r0 = k0.tip.t.copy(), k0.rotation.r.copy()
    if constraint_kind == "plane":
        c = PointToPlane("board", 0, [0, 0, 1], t0[2] - 0.01, 0.0)
        push = np.array([0.0, 0.0, -0.015])  # the plane is 10 mm below: 5 mm past it
    else:
        c = LineToPoint("entry", 0, t0 + np.array([0, 0, 0.08]), 0.002)
        push = np.array([0.0, 0.007, 0.0])  # shaft asked 7 mm off the entry point: 5 mm past r
    lim = JointLimits(arm.q_min, arm.q_max, arm.qd_max, k=10.0)
    qp = TeleopQP([7], [np.full(7, 0.01)], [lim], [c],
                  QPParameters(alpha=0.99, eta=50.0, eta_d=10.0, dt=1e-3),
                  discretization=discretization)
    worst, margin = 0.0, np.inf
    for i in range(5000):
        t_d = t0 + push + np.array([triangle_wave(i * 1e-3), 0.0, 0.0])
        res = qp.step([q], [arm.kinematics(q)], [Target(t_d, r0)])
        assert res.ok, res.status
        q = q + 1e-3 * res.q_dot[0]
        worst = max(worst, res.constraints[0].violation)
        margin = min(margin, lim.margin(q))
    last = qp.step([q], [arm.kinematics(q)], [Target(t_d, r0)])
    return worst, margin, last.constraints[0].distance


@pytest.mark.parametrize("kind,bound", [("plane", 1e-6), ("sphere", 10e-6)])
def test_sliding_press_keeps_vfi_violation_below_bound(kind, bound):
    worst, margin, d = slide_against(kind, "predictive")
    assert worst < bound
    assert margin > 0.0
    # the constraint was active: the tool sat on the boundary while sliding
    assert d == pytest.approx(0.0 if kind == "plane" else 0.002, abs=2e-5)


def test_predictive_discretization_beats_the_plain_row_on_the_entry_sphere():
    plain, _, _ = slide_against("sphere", "plain")
    predictive, _, _ = slide_against("sphere", "predictive")
    assert predictive < 0.1 * plain


def test_infeasible_constraints_hold_still_with_a_failure_status():
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    z = k.tip.t[2]
    # tip above z + 0.01 and below z - 0.01 at once: no q_dot satisfies both
    up = PointToPlane("up", 0, [0, 0, 1], z + 0.05, 0.0)
    down = PointToPlane("down", 0, [0, 0, -1], -(z - 0.05), 0.0)
    lim = JointLimits(arm.q_min, arm.q_max, arm.qd_max)
    for solver in ("piqp", "daqp", "quadprog"):
        qp = TeleopQP([7], [np.full(7, 0.01)], [lim], [up, down], QPParameters(eta_d=100.0), solver=solver)
        res = qp.step([q], [k], [Target(k.tip.t, k.rotation.r)])
        assert not res.ok, solver
        assert "holding still" in res.status
        np.testing.assert_array_equal(res.q_dot[0], np.zeros(7))


@pytest.mark.parametrize("where", ["q", "target", "rotation"])
def test_nan_input_holds_still_without_raising(where):
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    t_d, r_d = k.tip.t.copy(), k.rotation.r.copy()
    lim = JointLimits(arm.q_min, arm.q_max, arm.qd_max)
    qp = TeleopQP([7], [np.full(7, 0.01)], [lim], [], QPParameters())
    if where == "q":
        q = q.copy()
        q[3] = np.nan
    elif where == "target":
        t_d[1] = np.inf
    else:
        r_d[:] = np.nan
    res = qp.step([q], [k], [Target(t_d, r_d)])
    assert not res.ok
    assert np.all(np.isfinite(res.q_dot[0])) and not np.any(res.q_dot[0])


def test_joint_limits_stop_a_joint_at_its_limit_in_discrete_time():
    arm = Arm7()
    lim = JointLimits(arm.q_min, arm.q_max, arm.qd_max, k=1000.0)  # k capped at 1/dt
    q = arm.q_max - 1e-3
    for _ in range(50):
        lb, ub = lim.bounds(q, 1e-3)
        q = q + 1e-3 * ub  # the most aggressive admissible step
        assert np.all(q <= arm.q_max + 1e-15)
    lb, ub = lim.bounds(q, 1e-3)
    assert np.all(lb <= 1e-15) and np.all(ub >= -1e-15)  # q_dot = 0 stays admissible at the limit


def test_disabled_constraint_does_not_act_and_reports_disabled():
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    c = PointToPlane("board", 0, [0, 0, 1], k.tip.t[2] - 0.001, 0.0, enabled=False)
    qp = TeleopQP([7], [np.full(7, 0.01)], [None], [c], QPParameters(eta=50.0))
    res = qp.step([q], [k], [Target(k.tip.t - [0, 0, 0.02], k.rotation.r)])
    # unconstrained: the tip heads straight down at about eta * 20 mm
    v = k.tip.J_t @ res.q_dot[0]
    assert v[2] == pytest.approx(-50.0 * 0.02, rel=0.02)
    assert res.constraints[0].enabled is False
    c.enabled = True
    res = qp.step([q], [k], [Target(k.tip.t - [0, 0, 0.02], k.rotation.r)])
    v = k.tip.J_t @ res.q_dot[0]
    assert v[2] >= -10.0 * 0.001 - 1e-9  # eta_d * distance to the plane


def test_a_robot_that_does_not_move_does_not_wind_up_the_discretization_feedback():
    """If the commanded step is not executed (a held or saturated robot), the measured
    prediction error is first order, not a discretization error: the rows stay plain,
    so repeated steps at the same q keep the same bounds and never become infeasible."""
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    plane = PointToPlane("board", 0, [0, 0, 1], k.tip.t[2] - 0.01, 0.0)
    lim = JointLimits(arm.q_min, arm.q_max, arm.qd_max)
    qp = TeleopQP([7], [np.full(7, 0.01)], [lim], [plane], QPParameters(eta=50.0, eta_d=10.0))
    target = Target(k.tip.t - [0.0, 0.0, 0.05], k.rotation.r)
    first = qp.step([q], [k], [target])
    for _ in range(200):
        res = qp.step([q], [k], [target])  # q is never integrated
        assert res.ok, res.status
    # the same q, the same QP: the same answer as the first step
    np.testing.assert_allclose(res.q_dot[0], first.q_dot[0], atol=1e-9)
    v = k.tip.J_t @ res.q_dot[0]
    assert v[2] >= -10.0 * 0.01 - 1e-9  # still eta_d times the distance to the plane


def two_arm_qps():
    """Two QPs over one arm each, with constraints of their own."""
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    out = []
    for name in ("a", "b"):
        board = PointToPlane(f"{name}_board", 0, [0, 0, 1], float(k.tip.t[2]) - 0.02, 0.001)
        out.append(TeleopQP([7], [np.full(7, 0.01)], [JointLimits(arm.q_min, arm.q_max, arm.qd_max)], [board]))
    return out, q, k


def test_a_constraint_change_rebuilds_only_the_program_of_the_qp_holding_it():
    (qa, qb), q, k = two_arm_qps()
    target = [Target(k.tip.t - [0.0, 0.0, 0.05], k.rotation.r)]
    for qp in (qa, qb):
        for _ in range(3):
            qp.step([q], [k], target)
    assert (qa.program_builds, qb.program_builds) == (1, 1)
    qa.constraints[0].d_safe = 0.004  # a change of a's constraint
    for qp in (qa, qb):
        qp.step([q], [k], target)
    assert (qa.program_builds, qb.program_builds) == (2, 1)
    qb.constraints[0].enabled = False
    qb.limits = [None]  # and of b's limits
    for qp in (qa, qb):
        qp.step([q], [k], target)
    assert (qa.program_builds, qb.program_builds) == (2, 2)
    other = PointToPlane("nobody's", 0, [0, 0, 1], 0.0)
    other.d_pi = 1.0  # a constraint no QP holds
    for qp in (qa, qb):
        qp.step([q], [k], target)
    assert (qa.program_builds, qb.program_builds) == (2, 2)
    # the rebuilt program acts: a's board is 16 mm below the tip (20 mm, minus 4 mm d_safe)
    v = k.tip.J_t @ qa.step([q], [k], target).q_dot[0]
    assert v[2] == pytest.approx(-qa.params.eta_d * 0.016, rel=1e-6)


def test_a_kept_result_reports_the_distances_its_step_measured():
    """A StepResult holds its own data: later steps and constraint changes do not alter it."""
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    board = PointToPlane("board", 0, [0, 0, 1], float(k.tip.t[2]) - 0.03, 0.002)
    qp = TeleopQP([7], [np.full(7, 0.01)], [None], [board])
    target = [Target(k.tip.t - [0.0, 0.0, 0.05], k.rotation.r)]
    kept, kept_at = None, None
    for i in range(300):
        kins = [arm.kinematics(q)]
        res = qp.step([q], kins, target)
        if i == 10:
            kept, kept_at = res, board.measure_report(kins)
        q = res.q_next[0]
    board.d_safe = 0.005
    qp.step([q], [arm.kinematics(q)], target)
    now = board.measure_report([arm.kinematics(q)])
    assert now.distance < kept_at.distance - 0.005  # the tip moved toward the board since
    (rep,) = kept.constraints
    assert rep.distance == pytest.approx(kept_at.distance, abs=1e-12)
    assert rep.safe_distance == 0.002  # the d_safe of that step
    assert not any(isinstance(v, TeleopQP) for v in kept)
