"""Policy-training throughput: decisions/s of the project's sMDP PPO beside stock SB3 on the same env.

Both train with the default config's PPO settings (``config/config.yaml``: 4 copies, 512 steps per
copy per rollout, minibatch 256, 10 epochs, one thread) on the same env and seed; "project" is
``train_policy(..., fast=True)`` (SerialVecEnv, SMDPPPO's fast rollout path, foreach Adam) and
"stock" is ``fast=False`` (DummyVecEnv and SB3's own collect_rollouts). The two end with the same
weights, which the script checks. It prints wall-clock and process-CPU decisions/s (the CPU figure
is the steadier one on a busy machine) and the project/stock ratio, runs alternating, best of
``--repeats``.

    .venv/bin/python benchmarks/ppo.py [--decisions 32768] [--repeats 2] [--kind coverage|splatrl]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import time
from pathlib import Path

from splatrl.validation import load_config
from splatrl.rl.config import PPOConfig
from splatrl.rl.train import make_env_factory, train_policy

ROOT = Path(__file__).resolve().parents[1]


def one(make_env, cfg: PPOConfig, fast: bool) -> tuple[float, float, str]:
    """(wall s, CPU s, weights digest) of one training."""
    w0, c0 = time.perf_counter(), time.process_time()
    model, _, _ = train_policy(make_env, cfg, seed=0, progress_bar=False, fast=fast)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    digest = hashlib.sha256(b"".join(v.numpy().tobytes() for v in model.policy.state_dict().values())).hexdigest()
    return wall, cpu, digest[:16]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=32768)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--kind", choices=["coverage", "splatrl"], default="coverage",
                    help="env (splatrl uses the built-in synthetic reward map)")
    args = ap.parse_args()
    cfg = load_config([ROOT / "config" / "config.yaml"])
    ppo = dataclasses.replace(PPOConfig.from_dict(cfg["ppo"]), total_timesteps=args.decisions, checkpoint_interval=0)
    make_env = make_env_factory(cfg, args.kind)
    one(make_env, dataclasses.replace(ppo, total_timesteps=ppo.n_envs * ppo.n_steps), True)  # imports, caches
    best: dict[bool, tuple[float, float]] = {}
    digests = set()
    for _ in range(args.repeats):
        for fast in (False, True):
            wall, cpu, digest = one(make_env, ppo, fast)
            digests.add(digest)
            w, c = best.get(fast, (float("inf"), float("inf")))
            best[fast] = (min(w, wall), min(c, cpu))
    if len(digests) != 1:
        raise SystemExit(f"ppo benchmark: the two paths ended with different weights {sorted(digests)}")
    n = args.decisions
    for fast, name in ((False, "stock SB3"), (True, "project")):
        w, c = best[fast]
        print(f"{name:10s} {n / w:8.0f} decisions/s wall  {n / c:8.0f} decisions/s CPU  "
              f"({args.kind}, {n} decisions, best of {args.repeats})")
    (ws, cs), (wf, cf) = best[False], best[True]
    print(f"project / stock: {ws / wf:.2f}x wall, {cs / cf:.2f}x CPU; same final weights ({digests.pop()})")


if __name__ == "__main__":
    main()
