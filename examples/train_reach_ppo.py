"""Train a policy on the reach task with Stable-Baselines3's PPO and plot its learning curve.

    pip install -e '.[train]'      # gymnasium and stable-baselines3 (torch: install torch first)
    python examples/train_reach_ppo.py --steps 40000 --out docs/reach_ppo.png

The left PSM of the dVRK scene reaches goals drawn 30 mm around its start (some under the board,
behind the tip-board VFI); the observation is the env's Dict flattened into one Box. The curve is
the mean return of each rollout's finished episodes against the environment steps (observations
normalised by VecNormalize: the positions are centimetres apart in metres).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import app.learn  # noqa: F401  (registers vfi_teleop/Reach-v0)


def make_env():
    env = gym.make("vfi_teleop/Reach-v0", scene="dvrk_peg_transfer", robots=["psm_left"], monitor="action")
    return gym.wrappers.FlattenObservation(env)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=40000, help="environment steps to train (default 30000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="docs/reach_ppo.png", help="the learning curve (PNG); its data beside it (JSON)")
    args = p.parse_args(argv)

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)

    class Curve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.points: list[tuple[int, float]] = []
            self.finished: list[float] = []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.finished.append(float(info["episode"]["r"]))
            return True

        def _on_rollout_end(self) -> None:
            if self.finished:
                self.points.append((self.num_timesteps, float(np.mean(self.finished))))
                self.finished = []

    # positions are centimetres apart in metres: the policy sees them normalised (running mean and std)
    env = VecNormalize(DummyVecEnv([lambda: Monitor(make_env())]), norm_obs=True, norm_reward=False)
    model = PPO("MlpPolicy", env, n_steps=1000, batch_size=100, learning_rate=3e-4, gamma=0.98, seed=args.seed,
                verbose=0, device="cpu")
    curve = Curve()
    model.learn(total_timesteps=args.steps, callback=curve)
    steps, returns = zip(*curve.points)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 3.4))
    ax.plot(steps, returns, "o-", ms=3)
    ax.set_xlabel("environment steps (20 Hz actions)")
    ax.set_ylabel("mean episode return")
    ax.set_title("PPO on vfi_teleop/Reach-v0 (left PSM, dVRK scene)", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    out.with_suffix(".json").write_text(json.dumps({"steps": steps, "mean_return": returns}))
    print(f"return {returns[0]:.1f} -> {returns[-1]:.1f} over {steps[-1]} steps; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
