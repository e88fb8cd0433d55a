"""Raw environment throughput: steps/s of each inspection env in one process (no policy, no wrappers).

Actions are pre-sampled so the figure is the env's own cost; about one step in four requests a
capture. Episodes reset when they end (the reset cost is included). Goal: >= 20,000 steps/s each.

    .venv/bin/python benchmarks/env.py [--steps 20000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
import numpy as np

from splatrl.env import CoverageInspectionEnv, SplatRLInspectionEnv


def steps_per_second(env, n_steps: int, seed: int = 0) -> tuple[float, int]:
    """(steps/s, episodes finished) for ``n_steps`` raw env.step calls with random actions."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, size=(n_steps, 5)).astype(np.float32)
    actions[:, 4] -= 0.5  # capture on ~25 % of decisions
    actions[:, :3] *= 0.3  # gentle manoeuvres keep episodes long, as a trained policy does
    env.reset(seed=seed)
    episodes = 0
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            episodes += 1
            env.reset()
    return n_steps / (time.perf_counter() - t0), episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs (other cores may be busy)")
    args = ap.parse_args()
    for name, env in (("SplatRLInspection-v0", SplatRLInspectionEnv()), ("CoverageInspection-v0", CoverageInspectionEnv())):
        runs = [steps_per_second(env, args.steps, seed=r) for r in range(args.repeats)]
        best = max(r[0] for r in runs)
        print(f"{name:24s} {best:10.0f} steps/s (best of {args.repeats} x {args.steps} steps; "
              f"{runs[0][1]} episodes in the first run; goal 20000)")


if __name__ == "__main__":
    main()
