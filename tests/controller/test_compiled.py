"""The compiled step builds exactly the problem the test oracle builds (``reference_qp``).

A TeleopQP and a ``ReferenceQP`` (Problem (6) from the constraint objects' readable
``measure``, written independently of the compiled kernels) run in lockstep in closed
loop with every constraint kind; the H, f, W, w, lb, ub the solver gets and the joint
velocities must agree to rounding, also across the discretization feedback,
constraint toggles, d_safe, primitive and beta changes and the closest-feature
switches of the shaft pair.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller import (
    Cuboid,
    JointLimits,
    LineToPoint,
    PointToPlane,
    PointToPoint,
    QPParameters,
    ShaftToShaft,
    Target,
    TeleopQP,
    TipToTip,
)
from controller.constraints import ShaftToPoint
from controller.layout import pack

from .chain import Arm7, RandomChain
from .reference_qp import ReferenceQP
from .reference_rows import measure as reference_measure


def constraints(k0, k1):
    """One of every kind, near enough to be active, some with moving primitives."""
    mid = 0.5 * (k0.tip.t + k1.tip.t)
    plane = PointToPlane("plane", 0, [0.1, 0.2, 1.0], float(k0.tip.t[2]) - 0.01, 0.004)
    plane.n_dot = np.array([0.02, -0.01, 0.0])
    plane.d_pi_dot = 0.01
    box = Cuboid("box", 1, k1.tip.t + [0.004, -0.003, 0.002], [0.01, 0.02, 0.015], d_safe=0.001)
    ball = PointToPoint("ball", 0, k0.tip.t + [0.0, 0.012, 0.0], 0.01)
    ball.p_dot = np.array([0.0, -0.01, 0.005])
    entry = LineToPoint("entry", 1, k1.shaft.a.t + 0.3 * (k1.shaft.b.t - k1.shaft.a.t) + [0.002, 0, 0], 0.004)
    entry.p_dot = np.array([0.001, 0.0, -0.002])
    entry.d_safe_dot = 0.001
    tips = TipToTip("tips", 0, 1, float(np.linalg.norm(k0.tip.t - k1.tip.t)) - 0.002)
    shafts = ShaftToShaft("shafts", 0, 1, 0.02)
    artery = ShaftToPoint("artery", 0, k0.shaft.a.t + 0.6 * (k0.shaft.b.t - k0.shaft.a.t) + [0.0, 0.006, 0.0], 0.004)
    artery.p_dot = np.array([0.0, -0.004, 0.001])
    del mid
    return [plane, box, ball, entry, tips, shafts, artery]


def make_pair(arms, solver: str = "daqp"):
    """A TeleopQP and the oracle over the same robots, each with its own constraints."""
    qs = [a.q_home.copy() for a in arms]
    kins = [a.kinematics(q) for a, q in zip(arms, qs)]
    args = lambda: ([a.n for a in arms],  # noqa: E731
                    [np.full(arms[0].n, 0.01), np.linspace(0.005, 0.02, arms[1].n)],
                    [JointLimits(arms[0].q_min, arms[0].q_max, arms[0].qd_max), None],  # robot 2 unbounded
                    constraints(*kins),
                    QPParameters(alpha=0.9, beta=0.3, eta=40.0, eta_d=8.0, dt=1e-3))
    return TeleopQP(*args(), solver=solver), ReferenceQP(*args()), qs


def close(a, b, tol=1e-10):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    scale = 1.0 + np.max(np.abs(b), initial=0.0)
    assert np.max(np.abs(a - b), initial=0.0) <= tol * scale, np.max(np.abs(a - b))


def test_compiled_step_and_the_oracle_build_the_same_problem_in_closed_loop():
    left = Arm7(base=np.array([0.0, -0.06, 0.0]))
    right = Arm7(base=np.array([0.0, 0.06, 0.0]))
    right.qd_max = np.full(7, 1.5)
    arms = [left, right]
    fast, ref, q_fast = make_pair(arms)
    q_ref = [q.copy() for q in q_fast]
    k0 = [a.kinematics(q) for a, q in zip(arms, q_fast)]
    start = [k.tip.t.copy() for k in k0]
    rots = [k.rotation.r.copy() for k in k0]
    dt = fast.params.dt
    features, predicted = set(), 0
    for i in range(600):
        # targets sweep the tools toward each other and across the constraints
        phase = 2 * np.pi * i / 600
        push = 0.03 * np.array([np.sin(phase), np.cos(phase) - 1.0, -0.5 * np.sin(2 * phase)])
        targets = [Target(start[0] + push, rots[0]), Target(start[1] - push, rots[1])]
        if i == 200:  # live changes: toggle, d_safe, a primitive, beta
            for qp in (fast, ref):
                qp.constraints[2].enabled = False
                qp.constraints[5].d_safe = 0.025
                qp.constraints[0].d_pi = qp.constraints[0].d_pi - 0.002
                qp.params.beta = 0.8
        if i == 400:
            for qp in (fast, ref):
                qp.constraints[2].enabled = True
        kf = [a.kinematics(q) for a, q in zip(arms, q_fast)]
        kr = [a.kinematics(q) for a, q in zip(arms, q_ref)]
        predicted += ref.layout is not None and ref.executed(np.concatenate(q_ref))
        rf = fast.step(q_fast, kf, targets)
        rr = ref.step(q_ref, kr, targets)
        assert rf.ok and rr.ok, rf.status
        for got, want in zip(fast.last_problem(), rr.problem):
            close(got, want)
        close(np.concatenate(rf.q_dot), rr.q_dot, 1e-8)
        close(np.array(rf.t_tilde), rr.t_tilde)
        close(np.array(rf.r_tilde), rr.r_tilde)
        for c, rep in zip(fast.constraints, rf.constraints):
            if c.enabled:
                want = c.report_of(rr.D[c.id], rr.labels[c.id], True)
                assert rep.distance == pytest.approx(want.distance, abs=1e-9)
                assert rep.detail == want.detail
            else:
                assert c.id not in rr.D and rep.enabled is False
        features.add(rf.constraints[5].detail)
        q_fast = rf.q_next
        q_ref = [q + dt * qd for q, qd in zip(q_ref, np.split(rr.q_dot, [7]))]
        close(np.concatenate(q_fast), np.concatenate(q_ref), 1e-9)
    assert len(features) >= 2, features  # the shaft pair switched closest features
    assert predicted > 500  # the discretization feedback was in use most of the time
    active = [r.distance < 2 * r.safe_distance for r in rf.constraints]
    assert sum(active) >= 2


def test_compiled_step_accepts_kinematics_without_a_flat_block():
    """Kinematics objects with tip/rotation/shaft only (a custom robot) are packed."""
    chains = [RandomChain(7, seed=3, base=np.array([0.0, -0.2, 0.0])), RandomChain(6, seed=4)]
    qs = [c.random_q() for c in chains]
    kins = [c.kinematics(q) for c, q in zip(chains, qs)]
    args = ([7, 6], [np.full(7, 0.02), np.full(6, 0.02)], [None, None],
            [ShaftToShaft("s", 0, 1, 0.01), PointToPlane("p", 1, [0, 0, 1], -1.0)], QPParameters())
    qp, ref = TeleopQP(*args), ReferenceQP(*args)
    targets = [Target(k.tip.t + [0.01, 0.0, 0.0], k.rotation.r) for k in kins]
    res, want = qp.step(qs, kins, targets), ref.step(qs, kins, targets)
    assert res.ok and want.ok
    for got, w in zip(qp.last_problem(), want.problem):
        close(got, w)
    assert pack(kins[0]).shape == (28 + 22 * 7,)


def test_gi_in_the_compiled_step_gives_daqps_solution_in_closed_loop():
    left = Arm7(base=np.array([0.0, -0.06, 0.0]))
    right = Arm7(base=np.array([0.0, 0.06, 0.0]))
    arms = [left, right]
    runs = {}
    for solver in ("gi", "daqp"):
        qp, _, qs = make_pair(arms, solver)
        k0 = [a.kinematics(q) for a, q in zip(arms, qs)]
        start = [k.tip.t.copy() for k in k0]
        traj = []
        for i in range(300):
            push = 0.03 * np.array([np.sin(i / 50), np.cos(i / 50) - 1.0, 0.0])
            targets = [Target(start[0] + push, k0[0].rotation.r), Target(start[1] - push, k0[1].rotation.r)]
            res = qp.step(qs, [a.kinematics(q) for a, q in zip(arms, qs)], targets)
            assert res.ok, res.status
            qs = res.q_next
            traj.append(np.concatenate(res.q_dot))
        runs[solver] = np.array(traj)
    assert np.max(np.abs(runs["gi"])) > 0.05  # the robots moved
    assert np.max(np.abs(runs["gi"] - runs["daqp"])) < 1e-7


def test_a_changed_primitive_reaches_the_next_compiled_step():
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    plane = PointToPlane("floor", 0, [0, 0, 1], float(k.tip.t[2]) - 0.05)
    qp = TeleopQP([7], [np.full(7, 0.01)], [None], [plane])
    target = [Target(k.tip.t - [0, 0, 0.2], k.rotation.r)]  # pushes into the floor
    first = qp.step([q], [k], target)
    plane.d_pi = float(k.tip.t[2]) - 0.001  # floor raised to 1 mm below the tip
    second = qp.step([q], [k], target)
    v1 = (k.tip.J_t @ first.q_dot[0])[2]
    v2 = (k.tip.J_t @ second.q_dot[0])[2]
    # restricted zone: the tip's downward speed is at most eta_d * distance
    assert v1 == pytest.approx(-qp.params.eta_d * 0.05, rel=1e-6)
    assert v2 == pytest.approx(-qp.params.eta_d * 0.001, rel=1e-6)
    with pytest.raises(ValueError):
        plane.n[0] = 1.0  # primitives are read-only: assign a new array instead


def test_inconsistent_sizes_raise_a_clear_error_instead_of_reading_out_of_bounds():
    arm = Arm7()
    q = arm.q_home.copy()
    k = arm.kinematics(q)
    target = [Target(k.tip.t, k.rotation.r)]
    qp = TeleopQP([7], [np.full(7, 0.01)], [None], [PointToPlane("floor", 0, [0, 0, 1], -1.0)])
    with pytest.raises(ValueError, match="joint values"):
        qp.step([q[:6]], [k], target)
    with pytest.raises(ValueError, match="target"):
        qp.step([q], [k], [Target(k.tip.t[:2], k.rotation.r)])
    qp.constraints.append(TipToTip("tips", 0, 1, 0.01))  # robot 1 does not exist
    with pytest.raises(ValueError, match="'tips' couples robots"):
        qp.step([q], [k], target)


def psm_pair():
    from robots import psm

    left, right = psm("psm_left"), psm("psm_right")
    left.set_base([-0.03, 0.0, 0.12], [1.0, 0.0, 0.0, 0.0])
    right.set_base([0.03, 0.0, 0.12], [1.0, 0.0, 0.0, 0.0])
    return [left, right]


@pytest.mark.parametrize("segments", [("wrist", "shaft"), ("shaft", "wrist"), ("wrist", "wrist")])
def test_wrist_segments_compiled_equal_reference_and_finite_differences(segments):
    """The wrist (shaft end b -> tip) as a segment: compiled rows equal the reference ones
    (primitives.segment_from_points), and D's Jacobian equals central differences."""
    arms = psm_pair()
    rng = np.random.default_rng(7)
    c = ShaftToShaft("pair", 0, 1, 0.01, segments=segments)
    for _ in range(20):
        qs = [rng.uniform(a.q_min, a.q_max) * [0.3, 0.3, 1.0, 1.0, 0.8, 0.8] for a in arms]
        qs = [np.clip(q, a.q_min, a.q_max) for q, a in zip(qs, arms)]
        kins = [a.kinematics(q) for a, q in zip(arms, qs)]
        ref = reference_measure(c, kins)[0][0]
        args = ([6, 6], [np.full(6, 0.01)] * 2, [None, None], [c], QPParameters())
        qp, oracle = TeleopQP(*args), ReferenceQP(*args)
        targets = [Target(k.tip.t, k.rotation.r) for k in kins]
        qp.step(qs, kins, targets)
        for got, want in zip(qp.last_problem(), oracle.step(qs, kins, targets).problem):
            close(got, want)
        h = 1e-6
        J = np.concatenate([ref.J1, ref.J2])
        for col in range(12):
            dq = [np.zeros(6), np.zeros(6)]
            dq[col // 6][col % 6] = h
            Dp = reference_measure(c, [a.kinematics(q + d) for a, q, d in zip(arms, qs, dq)])[0][0].D
            Dm = reference_measure(c, [a.kinematics(q - d) for a, q, d in zip(arms, qs, dq)])[0][0].D
            assert (Dp - Dm) / (2 * h) == pytest.approx(J[col], abs=1e-7)


@pytest.mark.parametrize("protect_wrist", [True, False])
def test_wrist_segment_keeps_a_jaw_off_the_other_shaft_in_closed_loop(protect_wrist):
    """The left tip's target 4 mm beside a point of the right shaft. With the wrist-shaft
    constraint the left wrist stays d_safe away (pressed against it); with the shafts'
    constraint alone it comes much closer: the shaft segments end at the wrist."""
    arms = psm_pair()
    qs = [a.q_home.copy() for a in arms]
    k = [a.kinematics(q) for a, q in zip(arms, qs)]
    d_safe = 0.006
    wrist = ShaftToShaft("wrist_shaft", 0, 1, d_safe, segments=("wrist", "shaft"), enabled=protect_wrist)
    shafts = ShaftToShaft("shafts", 0, 1, d_safe)
    qp = TeleopQP([6, 6], [np.full(6, 0.01)] * 2, [JointLimits(a.q_min, a.q_max, a.qd_max) for a in arms],
                  [wrist, shafts])
    on_shaft = k[1].shaft.a.t + 0.7 * (k[1].shaft.b.t - k[1].shaft.a.t)  # a point on the right shaft
    targets = [Target(on_shaft + [0.004, 0.0, 0.0], k[0].rotation.r), Target(k[1].tip.t, k[1].rotation.r)]
    worst = np.inf
    for _ in range(3000):
        kins = [a.kinematics(q) for a, q in zip(arms, qs)]
        res = qp.step(qs, kins, targets)
        assert res.ok, res.status
        qs = res.q_next
        worst = min(worst, wrist.measure_report(kins).distance)
    if protect_wrist:
        assert worst >= d_safe - 1e-6
        assert worst == pytest.approx(d_safe, abs=2e-4)  # pressed against it
    else:
        assert worst < d_safe - 0.002


def test_a_row_of_an_unknown_kind_is_no_other_kinds_math_the_robots_hold_still():
    """A program row whose kind no kernel knows gives D = NaN: the step is non-finite, q_dot 0."""
    from app.tools.bench import dvrk_problem
    from controller.layout import KIND_GEOMETRY
    from controller.qp import NON_FINITE

    robots, qs, qp = dvrk_problem("daqp")
    kins = [r.kinematics(q) for r, q in zip(robots, qs)]
    targets = [Target(k.tip.t + [0.001, 0, 0], k.rotation.r) for k in kins]
    assert qp.step(qs, kins, targets).ok
    qp._program.kinds[0, KIND_GEOMETRY] = 99
    res = qp.step(qs, kins, targets)
    assert not res.ok and res.status == NON_FINITE
    assert all(np.array_equal(qd, np.zeros_like(qd)) for qd in res.q_dot)
