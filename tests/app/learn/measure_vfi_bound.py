"""The README's VFI-bound figures: the worst violation of each episode, over many seeds.

    python -m tests.app.learn.measure_vfi_bound peg 200      # PegTransfer-v0, 400 random actions
    python -m tests.app.learn.measure_vfi_bound master 200   # dvrk_peg_transfer, random master motion

Prints, per constraint, the median, p99 and max over the episodes of each episode's worst
violation (um), every control period checked. Episode e uses seed e.
"""

from __future__ import annotations

import sys

import numpy as np

from app.sim import commands as cmd
from app.sim.scene import load_scene
from app.sim.session import Session


def peg_episode(env, seed: int, steps: int = 400) -> dict:
    """Worst violation (m) of each enabled constraint in one episode of uniform random actions."""
    ids = [c.id for c in env.scene.constraints if c.enabled]
    env.action_space.seed(seed)
    env.reset(seed=seed)
    worst = dict.fromkeys(ids, 0.0)
    for _ in range(steps):
        _, _, term, _, info = env.step(env.action_space.sample())
        for c in ids:
            worst[c] = max(worst[c], info["violation"][c])
        if term:
            break
    return worst


def master_episode(seed: int, periods: int = 4000, speed: float = 0.2, tau: float = 0.1, box: float = 0.08,
                   scene: str = "dvrk_peg_transfer") -> dict:
    """Worst violation (m) of each VFI with every master moved by an Ornstein-Uhlenbeck velocity
    (``speed`` m/s, correlation time ``tau`` s) in a box of +-``box`` m around its start."""
    sc = load_scene(scene)
    s = Session(sc)
    lay = s.period_layout
    ids = [c.id for c in sc.constraints if c.enabled and c.kind != "joint-limits"]
    at = np.array([lay.constraint(c).violation.start for c in ids])
    row = np.empty(lay.size)
    rng = np.random.default_rng(seed)
    start = {m.name: np.array(m.start.position) for m in sc.masters}
    pos = {n: p.copy() for n, p in start.items()}
    vel = {n: np.zeros(3) for n in start}
    worst, dt = np.zeros(len(ids)), sc.controller.dt
    for _ in range(periods):
        for n in start:
            vel[n] += -vel[n] * dt / tau + speed * np.sqrt(2 * dt / tau) * rng.standard_normal(3)
            pos[n] = np.clip(pos[n] + vel[n] * dt, start[n] - box, start[n] + box)
            s.apply(cmd.SetMasterPose(n, tuple(pos[n]), (1.0, 0.0, 0.0, 0.0)))
        s.step(1)
        s.period_row(row)
        worst = np.maximum(worst, np.nan_to_num(row[at]))
    return dict(zip(ids, worst.tolist()))


def summary(episodes: list[dict]) -> str:
    lines = []
    for c in episodes[0]:
        v = np.array([e[c] for e in episodes]) * 1e6
        lines.append(f"{c}: median {np.median(v):.3f} p99 {np.percentile(v, 99):.3f} max {v.max():.3f} um "
                     f"({(v > 1.0).sum()} of {v.size} episodes > 1 um)")
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    kind, n = argv[0], int(argv[1])
    if kind == "peg":
        from app.learn.envs import PegTransferEnv

        env = PegTransferEnv("dvrk_peg_transfer")
        episodes = [peg_episode(env, e) for e in range(n)]
    else:
        episodes = [master_episode(e) for e in range(n)]
    print(summary(episodes))


if __name__ == "__main__":
    main(sys.argv[1:])
