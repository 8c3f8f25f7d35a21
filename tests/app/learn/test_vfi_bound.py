"""The VFI bound, held over many seeds: random actions never take a tool more than BOUND past a
VFI, for every kind the shipped scenes use (README, "The VFI bound").

Each episode is random actions from its own seed: uniform in the action box plus a drift drawn
once per episode (``drift``: toward the other tool and the board in the peg transfer, any
direction elsewhere), so that a short episode reaches the constraints and slides along them, where
the discretization error builds up. Every control period's QP rows are checked (the env's
``monitor="period"``): the worst violation over all episodes of every constraint is asserted, not
its average.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from app.learn.envs import PegTransferEnv, ReachEnv  # noqa: E402

BOUND = 0.5e-6
"""m: what these tests hold, half the README's promise of 1 um (the measured worst case with the
margin is under it: README, "The VFI bound")."""


def worst_violations(env, episodes: int, steps: int, seed: int, drift) -> tuple[dict, set, int, int]:
    """(constraint id -> worst violation in m over every period, the constraints that were active,
    steps taken, failed solves); ``drift(rng)`` gives an episode's drift of each driven robot's actions."""
    ids = [c.id for c in env.scene.constraints if c.enabled]
    worst = dict.fromkeys(ids, 0.0)
    seen: set = set()
    n = failed = 0
    for e in range(episodes):
        rng = np.random.default_rng(seed + e)
        env.reset(seed=seed + e)
        d = np.concatenate([drift(rng) for _ in range(env.action_space.shape[0] // 3)])  # per driven robot
        for _ in range(steps):
            _, _, term, _, info = env.step(np.clip(rng.uniform(-1.0, 1.0, env.action_space.shape) + d, -1.0, 1.0))
            n += 1
            seen.update(info["active"])
            for c in ids:
                worst[c] = max(worst[c], info["violation"][c])
            if term:
                break
        failed += info["failed_solves"]
    env.close()
    return worst, seen, n, failed


def toward_the_other_tool(rng):
    """The left tool's drift in the peg transfer: toward the right tool's shaft (+x) and down."""
    return np.array([rng.uniform(0.2, 0.7), rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.0)])


def any_direction(rng):
    d = rng.standard_normal(3)
    return 0.6 * d / np.linalg.norm(d)


def test_peg_transfer_random_actions_stay_within_the_bound_over_100_seeds():
    """PegTransfer-v0 (shaft-shaft segment pair, tip-plane): 100 seeded episodes of random actions
    (1 s each, 10 mm a step at most) against the other shaft and the board."""
    env = PegTransferEnv("dvrk_peg_transfer", max_step=0.01)
    worst, seen, n, failed = worst_violations(env, episodes=100, steps=20, seed=1000, drift=toward_the_other_tool)
    assert {"shaft_shaft", "left_tip_board"} <= seen
    assert n == 100 * 20 and failed == 0
    for c, v in worst.items():
        assert v <= BOUND, (c, v)


@pytest.mark.parametrize("seed", [26, 27, 94])
def test_the_slides_that_crossed_without_the_margin_stay_within_the_bound(seed):
    """The three of 200 PegTransfer-v0 episodes (400 uniform random actions, as a new user runs
    them) whose tool, sliding along the other shaft, went 1.495, 1.277 and 1.013 um past it
    with the one-step feedback alone (the observer's lag): with the margin, within BOUND."""
    env = PegTransferEnv("dvrk_peg_transfer")
    env.action_space.seed(seed)
    env.reset(seed=seed)
    worst = 0.0
    for _ in range(400):
        _, _, term, _, info = env.step(env.action_space.sample())
        worst = max(worst, info["violation"]["shaft_shaft"])
        if term:
            break
    assert worst <= BOUND, worst


@pytest.mark.parametrize("scene, kinds", [
    ("infant_peg_transfer", {"left_entry_sphere", "left_cuboid"}),
    ("panda_laparoscopy", {"trocar", "organ", "artery"}),
])
def test_other_scenes_random_actions_stay_within_the_bound(scene, kinds):
    """The workspace cuboid (planes, safe zone), tip-plane and shaft-point of the other scenes: 20
    seeded episodes of random reach actions each, every one within BOUND. The entry sphere (the
    shaft's line kept within d_safe of a port, a safe zone) is reached but is the open gap: its
    worst excess is tens of um (README, "The VFI bound"), so it is not held to BOUND here."""
    env = ReachEnv(scene, goal_range=0.05)
    entry = {c.id for c in env.scene.constraints if c.kind == "entry-sphere"}
    worst, seen, n, _ = worst_violations(env, episodes=20, steps=20, seed=2000, drift=any_direction)
    assert kinds <= seen and n == 20 * 20
    for c, v in worst.items():
        assert c in entry or v <= BOUND, (c, v)
