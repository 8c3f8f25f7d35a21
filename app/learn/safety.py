"""Random actions in the peg-transfer env, with and without the QP's VFIs: the worst violation
of every constraint (the BENCHMARKS section and its test)."""

from __future__ import annotations


def random_violations(episodes: int = 100, steps: int = 400, safe: bool = True, seed: int = 0,
                      scene: str = "dvrk_peg_transfer") -> dict:
    """Uniform random actions for ``episodes`` episodes of ``steps`` steps each; returns
    {"worst": constraint id -> worst violation (m), "steps", "violating_steps": id -> steps with
    a violation > 1 um, "failed_solves"}."""
    from .envs import PegTransferEnv

    env = PegTransferEnv(scene, safe=safe)
    env.action_space.seed(seed)
    ids = [c.id for c in env.scene.constraints if c.enabled]
    worst = dict.fromkeys(ids, 0.0)
    bad = dict.fromkeys(ids, 0)
    n = failed = 0
    for e in range(episodes):
        env.reset(seed=seed + e)
        for _ in range(steps):
            _, _, term, _, info = env.step(env.action_space.sample())
            n += 1
            for c in ids:
                v = info["violation"][c]
                worst[c] = max(worst[c], v)
                bad[c] += v > 1e-6
            if term:
                break
        failed += info["failed_solves"]
    env.close()
    return {"worst": worst, "steps": n, "violating_steps": bad, "failed_solves": failed}
