"""Policy-training throughput: decisions/s of the project's sMDP PPO beside stock SB3 on the same env.

All train with the default config's PPO settings (``config/config.yaml``: 4 copies, 512 steps per
copy per rollout, minibatch 256, 10 epochs, one thread) on the same env and seed:

* "stock SB3": ``fast=False`` (DummyVecEnv, SB3's own collect_rollouts and train);
* "sb3 exact": ``ppo.implementation: sb3`` (SerialVecEnv, SMDPPPO's exact fast paths), which must
  end with stock SB3's weights (the script checks);
* "numpy": ``ppo.implementation: numpy`` (:mod:`splatrl.rl.fused`: the same algorithm in numpy;
  float-level differences, so its weights are not compared);
* "c": ``ppo.implementation: c``, the default (:mod:`splatrl.rl.cfused`: fused.py's algorithm on
  the project's C kernels, csrc/ppo.c; float-level differences from both).

It prints wall-clock and process-CPU decisions/s (the CPU figure is the steadier one on a busy
machine), the CPU µs per decision spent collecting rollouts (policy step, env step, buffer,
callbacks) and in the PPO update, and each path's ratio to stock; runs alternate, best of
``--repeats``.

Last, the deterministic action of one observation as the evaluation episodes take it (the stage's
2 × ``eval_episodes`` episodes after training): SB3's ``model.predict`` against
:class:`splatrl.rl.smdp.DeterministicActor` (the same torch operations; the script checks the
actions are equal), µs per decision.

``--set KEY=VALUE`` (repeatable; ``ppo`` section keys, e.g. ``--set n_envs=16 --set n_steps=128``)
also times the default implementation at those settings and prints its ratio to stock SB3 at the
default ones: what a setting change would buy.

    .venv/bin/python benchmarks/ppo.py [--decisions 32768] [--repeats 2] [--kind coverage|splatrl] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
import time
from pathlib import Path

import numpy as np
import yaml

from splatrl.rl import smdp
from splatrl.rl.config import PPOConfig
from splatrl.rl.smdp import DeterministicActor
from splatrl.rl.train import make_env_factory, train_policy
from splatrl.validation import load_config

ROOT = Path(__file__).resolve().parents[1]
_PARTS = {"collect_rollouts": 0.0, "train": 0.0}  # CPU s inside SMDPPPO's methods during one()
_LAST: dict = {}  # the model of the latest one()


def _timed(name: str):
    inner = getattr(smdp.SMDPPPO, name)

    def wrapper(self, *args, **kwargs):
        c0 = time.process_time()
        try:
            return inner(self, *args, **kwargs)
        finally:
            _PARTS[name] += time.process_time() - c0

    return wrapper


for _name in _PARTS:
    setattr(smdp.SMDPPPO, _name, _timed(_name))


def eval_decisions(model, make_env, n_obs: int = 2000, repeats: int = 3) -> tuple[float, float]:
    """CPU µs per deterministic action of one observation: (SB3's predict, DeterministicActor),
    best of ``repeats``, over ``n_obs`` observations of random-action episodes of the env."""
    env = make_env()
    rng = np.random.default_rng(0)
    obs_list, (obs, _) = [], env.reset(seed=0)
    while len(obs_list) < n_obs:
        obs_list.append(obs)
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 5).astype(np.float32))
        if terminated or truncated:
            obs, _ = env.reset()
    actor = DeterministicActor(model)
    ways = {"predict": lambda o: model.predict(o, deterministic=True)[0], "actor": lambda o: actor.predict(o)[0]}
    if not np.array_equal(np.stack([ways["predict"](o) for o in obs_list]), np.stack([ways["actor"](o) for o in obs_list])):
        raise SystemExit("ppo benchmark: DeterministicActor's actions differ from SB3's predict")
    best = {}
    for _ in range(repeats):
        for name, f in ways.items():
            c0 = time.process_time()
            for o in obs_list:
                f(o)
            best[name] = min(best.get(name, math.inf), (time.process_time() - c0) / n_obs * 1e6)
    return best["predict"], best["actor"]


def one(make_env, cfg: PPOConfig, fast: bool) -> tuple[float, float, float, float, str]:
    """(wall s, CPU s, collection CPU s, update CPU s, weights digest) of one training."""
    for k in _PARTS:
        _PARTS[k] = 0.0
    w0, c0 = time.perf_counter(), time.process_time()
    model, _, _ = train_policy(make_env, cfg, seed=0, progress_bar=False, fast=fast)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    _LAST["model"] = model
    digest = hashlib.sha256(b"".join(v.numpy().tobytes() for v in model.policy.state_dict().values())).hexdigest()
    return wall, cpu, _PARTS["collect_rollouts"], _PARTS["train"], digest[:16]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=32768)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--kind", choices=["coverage", "splatrl"], default="coverage",
                    help="env (splatrl uses the built-in synthetic reward map)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="also time the project at these ppo settings (YAML values)")
    args = ap.parse_args()
    cfg = load_config([ROOT / "config" / "config.yaml"])
    ppo = dataclasses.replace(PPOConfig.from_dict(cfg["ppo"]), total_timesteps=args.decisions, checkpoint_interval=0)
    changes = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in args.set)}
    sb3 = dataclasses.replace(ppo, implementation="sb3")
    runs = {"stock SB3": (sb3, False), "sb3 exact": (sb3, True), "numpy": (dataclasses.replace(ppo, implementation="numpy"), True),
            "c": (dataclasses.replace(ppo, implementation="c"), True)}
    if changes:
        changed = dataclasses.replace(ppo, **{k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()})
        runs["default*"] = (changed, True)
    make_env = make_env_factory(cfg, args.kind)
    one(make_env, dataclasses.replace(ppo, total_timesteps=ppo.n_envs * ppo.n_steps), True)  # imports, caches
    best: dict[str, tuple[float, ...]] = {}  # name: (best wall, then the CPU, collection, update of the best CPU run)
    digests: dict[str, set] = {name: set() for name in runs}
    for _ in range(args.repeats):
        for name, (c, fast) in runs.items():
            wall, *cpu, digest = one(make_env, c, fast)
            digests[name].add(digest)
            w, *b = best.get(name, (wall, *cpu))
            best[name] = (min(w, wall), *min(b, cpu))
    if len(digests["stock SB3"] | digests["sb3 exact"]) != 1:
        raise SystemExit(f"ppo benchmark: stock SB3 and the exact path ended with different weights {digests}")
    n = args.decisions
    for name, (w, c, collect, update) in best.items():
        print(f"{name:10s} {n / w:8.0f} decisions/s wall  {n / c:8.0f} decisions/s CPU  "
              f"(collection {collect / n * 1e6:5.1f} + update {update / n * 1e6:5.1f} µs CPU per decision; "
              f"{args.kind}, {n} decisions, best of {args.repeats})")
    ws, cs, *_ = best["stock SB3"]
    for name in [k for k in best if k != "stock SB3"]:
        w, c, *_ = best[name]
        what = {"sb3 exact": f"; the same final weights as stock ({digests[name].pop()})",
                "default*": " at " + ", ".join(f"{k}={v}" for k, v in changes.items())}.get(name, "")
        print(f"{name} / stock: {ws / w:.2f}x wall, {cs / c:.2f}x CPU{what}")
    sb3_us, actor_us = eval_decisions(_LAST["model"], make_env)
    print(f"evaluation action: SB3 predict {sb3_us:.1f} µs, DeterministicActor {actor_us:.1f} µs CPU per decision "
          f"({sb3_us / actor_us:.2f}x; the same actions)")


if __name__ == "__main__":
    main()
