"""Period rows (app/sim/period.py): each control period's state, by name, equal to the
session's own state and to what the step's QP measured."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.sim import commands
from app.sim.session import Session

IDENTITY = [1.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("scene_id", ["dvrk_peg_transfer", "infant_peg_transfer"])
def test_a_row_holds_the_sessions_state_by_name(scene_id):
    s = Session.from_id(scene_id)
    name = s.scene.masters[0].name
    start = np.array(s.scene.masters[0].start.position)
    s.set_params(beta=0.3)
    for k in range(30):
        s.apply(commands.master_pose(s.scene, name, start + [0.001 * k, 0, -0.002 * k], IDENTITY, t=0.5 + k))
        s.step(5)
    lay = s.period_layout
    row = np.full(lay.size, np.nan)
    s.period_row(row)
    unmeasured = [lay.slices[f"constraint/{c.id}/distance"].start for c in s.scene.constraints if not s.enabled[c.id]]
    unstamped = [lay.slices[f"master/{m.name}/stamp"].start for m in s.scene.masters if m.name != name]
    assert not np.any(np.isnan(np.delete(row, unmeasured + unstamped)))  # every field written
    f = lambda key: lay.field(row, key)  # noqa: E731
    assert f("time")[0] == s.t and f("steps")[0] == s.steps == 150 and f("beta")[0] == 0.3 and f("ok")[0] == 1.0
    for i, r in enumerate(s.robots):
        assert np.array_equal(f(f"robot/{r.name}/q"), s.q[i])
        assert np.array_equal(f(f"robot/{r.name}/q_dot"), s.last.q_dot[i])
        assert np.array_equal(f(f"robot/{r.name}/tip_position"), s.kins[i].tip.t)
        assert np.array_equal(f(f"robot/{r.name}/tip_wxyz"), s.kins[i].rotation.r)
        assert np.array_equal(f(f"robot/{r.name}/desired_position"), s.targets[i].t_d)
    m = s.masters[name]
    assert np.array_equal(f(f"master/{name}/force"), m.force) and np.linalg.norm(m.force) > 0.0
    assert np.array_equal(f(f"master/{name}/position"), m.position)
    assert f(f"master/{name}/stamp")[0] == 29.5  # the t of the last pose input
    measured = {c.id: c for c in s.last.constraints}  # what this step's QP measured
    for cs in s.scene.constraints:
        d, ds, v = (f(f"constraint/{cs.id}/{k}")[0] for k in ("distance", "safe_distance", "violation"))
        assert f(f"constraint/{cs.id}/enabled")[0] == float(s.enabled[cs.id])
        if cs.kind == "joint-limits":
            i = s.scene.robot_index(cs.robots[0])
            r = s.robots[i]
            assert d == pytest.approx(float(np.min(np.minimum(s.q[i] - r.q_min, r.q_max - s.q[i]))), abs=1e-15)
        elif s.enabled[cs.id]:
            rep = measured[cs.id]
            assert (d, ds, v) == pytest.approx((rep.distance, rep.safe_distance, rep.violation), abs=1e-15)
        else:
            assert math.isnan(d)
