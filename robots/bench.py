"""Timing of ``Robot.kinematics`` (the per-step robot cost of the controller).

``python -m robots.bench [--steps N]`` prints median / p90 / p99 in microseconds for
both models; ``bench_kinematics(robot)`` returns them as a dict.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from .robot import Robot


def bench_kinematics(robot: Robot, steps: int = 5000, seed: int = 0, warmup: int = 200) -> dict[str, float]:
    """Median / p90 / p99 / mean (us) of one ``robot.kinematics(q)`` call over random q.

    q is drawn uniformly within the joint limits; every call is timed on its own
    with ``time.perf_counter_ns`` (includes about 0.1 us of timer overhead).
    """
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.q_min, robot.q_max, size=(steps + warmup, robot.n))
    kin = robot.kinematics
    clock = time.perf_counter_ns
    for q in qs[:warmup]:
        kin(q)
    ns = np.empty(steps)
    for i, q in enumerate(qs[warmup:]):
        t0 = clock()
        kin(q)
        ns[i] = clock() - t0
    us = ns / 1e3
    return {
        "robot": robot.name,
        "n": robot.n,
        "steps": steps,
        "median_us": float(np.median(us)),
        "p90_us": float(np.percentile(us, 90)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_us": float(us.mean()),
    }


def main(argv: list[str] | None = None) -> None:
    """Print the timing of both models (JSON with --json)."""
    from . import psm, smartarm

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    results = [bench_kinematics(f(), args.steps) for f in (psm, smartarm)]
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for r in results:
            print(f"{r['robot']:>9} (n={r['n']}): median {r['median_us']:.1f} us, p90 {r['p90_us']:.1f} us, p99 {r['p99_us']:.1f} us")


if __name__ == "__main__":
    main()
