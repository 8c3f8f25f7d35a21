"""The VFI bound, held over many seeds: random actions never take a tool more than BOUND past a
VFI, for every kind the shipped scenes use (README, "The VFI bound").

Each episode is random actions from its own seed (``reset(seed)`` and the action space seeded
alike), and every control period's QP rows are checked (the env's ``monitor="period"``): the
worst violation over all episodes of every constraint is asserted, not its average.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from app.learn.envs import PegTransferEnv, ReachEnv  # noqa: E402

BOUND = 1e-6
"""m: the promise. The measured worst case with the margin is far under it (README)."""


def worst_violations(env, episodes: int, steps: int, seed: int) -> tuple[dict, int, int]:
    """(constraint id -> worst violation in m over every period, steps taken, failed solves)."""
    ids = [c.id for c in env.scene.constraints if c.enabled]
    worst = dict.fromkeys(ids, 0.0)
    n = failed = 0
    for e in range(episodes):
        env.action_space.seed(seed + e)
        env.reset(seed=seed + e)
        for _ in range(steps):
            _, _, term, _, info = env.step(env.action_space.sample())
            n += 1
            for c in ids:
                worst[c] = max(worst[c], info["violation"][c])
            if term:
                break
        failed += info["failed_solves"]
    env.close()
    return worst, n, failed


def active_anywhere(env, seed: int, steps: int) -> set:
    """The constraints that bound Problem (6) in one episode (the test reaches them)."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    seen = set()
    for _ in range(steps):
        seen.update(env.step(env.action_space.sample())[4]["active"])
    return seen


def test_peg_transfer_random_actions_stay_within_the_bound_over_100_seeds():
    """PegTransfer-v0 (shaft-shaft segment pair, tip-plane): 100 seeded episodes of random actions,
    the tools pushed fast (10 mm a step) so that every episode meets the board and the other shaft."""
    env = PegTransferEnv("dvrk_peg_transfer", max_step=0.01)
    assert {"shaft_shaft", "left_tip_board"} <= active_anywhere(env, 999, 60)
    worst, n, failed = worst_violations(env, episodes=100, steps=60, seed=1000)
    assert n == 100 * 60 and failed == 0
    for c, v in worst.items():
        assert v <= BOUND, (c, v)


@pytest.mark.parametrize("scene, kinds", [
    ("infant_peg_transfer", {"left_entry_sphere", "left_cuboid"}),
    ("panda_laparoscopy", {"trocar", "organ"}),
])
def test_other_scenes_random_actions_stay_within_the_bound(scene, kinds):
    """The entry sphere (line-point), the workspace cuboid (planes, safe zone), tip-plane and
    shaft-point of the other scenes: 20 seeded episodes of random reach actions each."""
    env = ReachEnv(scene, max_step=0.01, goal_range=0.05)
    assert kinds <= active_anywhere(env, 999, 60)
    worst, n, failed = worst_violations(env, episodes=20, steps=60, seed=2000)
    assert failed == 0
    for c, v in worst.items():
        assert v <= BOUND, (c, v)
    assert np.isfinite(list(worst.values())).all()
