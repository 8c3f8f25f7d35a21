"""A snapshot built over two control periods (``Session.deferred_snapshot`` after one step,
``complete_snapshot`` after the next) equals the snapshot taken at once: the next step's QP
measured the constraints at the deferred snapshot's state."""

from __future__ import annotations

import numpy as np
import pytest

from app.sim.session import Session


def _drive(s: Session, k: int) -> None:
    for j, m in enumerate(s.scene.masters):
        p = np.array(m.start.position) + [(1 if j else -1) * 4e-4 * k, 1e-4 * k, -2e-4 * k]
        s.set_master_pose(m.name, p, m.start.wxyz)


@pytest.mark.parametrize("scene", ["dvrk_peg_transfer", "infant_peg_transfer"])
def test_the_completed_snapshot_is_the_snapshot_of_its_instant(scene):
    s = Session.from_id(scene)
    off = s.scene.constraints[0].id
    checked = 0
    for k in range(240):
        _drive(s, k)
        if k == 100:
            s.set_constraint_enabled(off, False)  # a disabled constraint is measured at the snapshot's kinematics
        s.step(1)
        if k % 20 == 19:
            d, full = s.deferred_snapshot(), s.snapshot()
            _drive(s, k + 1)
            s.step(1)
            done = s.complete_snapshot(d)
            assert done.steps == full.steps and done.robots == full.robots and done.masters == full.masters
            for a, b in zip(full.constraints, done.constraints, strict=True):
                assert (a.id, a.enabled, a.detail, a.geometry) == (b.id, b.enabled, b.detail, b.geometry)
                assert b.distance == pytest.approx(a.distance, rel=1e-12, abs=1e-15)
                assert b.violation == pytest.approx(a.violation, rel=1e-12, abs=1e-15)
            checked += 1
    assert checked == 12
    assert any(not c.enabled and c.distance is not None for c in s.snapshot().constraints)


def test_after_a_reset_between_the_two_halves_the_snapshot_is_of_now():
    s = Session.from_id("dvrk_peg_transfer")
    for k in range(50):
        _drive(s, k)
        s.step(1)
    d = s.deferred_snapshot()
    s.reset()
    s.step(1)
    done = s.complete_snapshot(d)
    assert done.steps == 1 and done == s.snapshot()
