"""Policy quality and speed of a changed PPO setting against the default one, on the same envs.

A PPO setting that trains faster (more env copies, a larger minibatch) is an engineering choice
only if the policies it trains are not worse. This script trains both policy kinds (coverage and
Splat-RL iteration 1) at the default ``ppo`` settings and at a changed one (``--set KEY=VALUE``,
``ppo`` section keys) for several PPO seeds (``--seeds``), at equal decisions
(``ppo.total_timesteps``), on the same envs: the coverage env of the default run's dataset and the
Splat-RL env of its reward model, both fixed (seed 0's chain), so the seeds vary only the policy
training. Each training is an ordinary ``train_policy`` stage job (content-keyed folders under
``results/train_policy/``, reused when they exist: the default setting at seed 0 is the default
run's own job), evaluated by the stage itself: 50 deterministic episodes from the same random
starts (``ppo.eval_seed``), beside the random policy on the same starts.

The upstream folders (dataset, reward model) must exist: run ``snakemake --cores 2 reward_model``
(or the default run) first. Prints, per kind and setting, the mean over seeds of evaluation return,
completion rate, captures, ΔV and training decisions/s, the paired difference (changed − default,
seed by seed) with its range, and writes every job's row to ``--csv``.

    .venv/bin/python benchmarks/ppo_settings.py --set n_envs=16 --set n_steps=128 --set batch_size=512 \
        [--seeds 0 1 2] [--jobs 2] [--csv results/ppo_settings.csv]
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
import pandas as pd
import yaml

from splatrl.core.io import TIMINGS_FILE
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.pipeline.keys import make_job
from splatrl.pipeline.plan import plan
from splatrl.pipeline.runner import run_spec
from splatrl.rl.config import PPOConfig
from splatrl.validation import load_config

ROOT = Path(__file__).resolve().parents[1]
KINDS = {"coverage": "dataset", "splatrl": "reward_model"}  # kind: the input its env is built from
METRICS = ("mean_return", "completion_rate", "mean_captures", "mean_delta_v", "decisions_per_s")


def jobs_for(cfg: dict, base: dict, changes: dict, seeds: list[int]) -> list[tuple[str, str, int, object]]:
    """(setting, kind, seed, train_policy job) for both settings, both kinds and every seed; the
    inputs are the default run's (``base``: the plan of ``cfg``, seed ``cfg["seed"]``) dataset and
    reward model."""
    out = []
    for setting, overlay in (("default", {}), ("changed", changes)):
        for kind, role in KINDS.items():
            for seed in seeds:
                c = copy.deepcopy(cfg)
                c["seed"] = int(seed)
                c["ppo"].update(overlay)
                PPOConfig.from_dict(c["ppo"])  # a bad key or value fails here, before any training
                job = make_job("train_policy", c, {"kind": kind, "iteration": 1}, **{role: base[role]})
                out.append((setting, kind, int(seed), job))
    return out


def _run(spec: dict) -> str:
    return str(run_spec(spec))


def row(setting: str, kind: str, seed: int, folder: Path, results: Path) -> dict:
    """One job's evaluation (the policy's, and the random policy's return on the same starts) and
    training decisions/s; ``folder`` relative to ``results``."""
    doc = json.loads((folder / METRICS_FILE).read_text())
    timings = json.loads((folder / TIMINGS_FILE).read_text())
    ev = doc["policy"]
    return {"setting": setting, "kind": kind, "seed": seed, "folder": str(folder.relative_to(results)),
            **{k: ev[k] for k in METRICS[:-1]}, "decisions_per_s": timings["env_steps_per_s"],
            "random_return": doc["random"]["mean_return"]}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", required=True, metavar="KEY=VALUE", help="the changed ppo setting")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--configfile", type=Path, action="append", default=[], help="overlay config (repeatable)")
    ap.add_argument("--results", type=Path, default=ROOT / "results")
    ap.add_argument("--jobs", type=int, default=2, help="trainings run at once (each on one thread)")
    ap.add_argument("--csv", type=Path, default=None, help="write every job's row here")
    args = ap.parse_args()
    cfg = load_config([ROOT / "config" / "config.yaml", *args.configfile])
    changes = {}
    for s in args.set:
        key, sep, value = s.partition("=")
        if not sep or key not in cfg["ppo"]:
            raise SystemExit(f"ppo_settings: --set {s!r}: expected KEY=VALUE with KEY one of {sorted(cfg['ppo'])}")
        changes[key] = yaml.safe_load(value)
    base = plan(cfg)
    todo = jobs_for(cfg, base, changes, args.seeds)
    for role in KINDS.values():
        if not base[role].path(args.results).is_dir():
            raise SystemExit(f"ppo_settings: {base[role].path(args.results)} ({role}) is missing: "
                             "run `snakemake --cores 2 reward_model` first")  # fmt: skip
    print(f"ppo_settings: {len(todo)} trainings ({sum(not j.path(args.results).is_dir() for *_, j in todo)} to run); "
          f"changed: {changes}", flush=True)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        folders = list(pool.map(_run, [j.spec(args.results) for *_, j in todo]))
    df = pd.DataFrame([row(s, k, seed, Path(f), args.results) for (s, k, seed, _), f in zip(todo, folders)])
    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        df.to_csv(args.csv, index=False, float_format="%.6g")
    pd.set_option("display.width", 200)
    print(df.groupby(["kind", "setting"])[list(METRICS)].mean().round(3).to_string())
    wide = df.pivot_table(index=["kind", "seed"], columns="setting", values=list(METRICS))
    for kind in KINDS:
        d = wide.loc[kind]
        parts = []
        for m in METRICS:
            diff = d[(m, "changed")] - d[(m, "default")]
            parts.append(f"{m} {diff.mean():+.3f} [{diff.min():+.3f}, {diff.max():+.3f}]")
        print(f"{kind}: changed - default, mean [min, max] over seeds {args.seeds}: " + "; ".join(parts))
        ratio = d[("decisions_per_s", "changed")] / d[("decisions_per_s", "default")]
        print(f"{kind}: training decisions/s changed / default: {ratio.mean():.2f}x")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
