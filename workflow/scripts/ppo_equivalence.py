"""A fused PPO path against SB3's arithmetic, in distribution: ``docs/results/ppo_equivalence_c/``
(the c path, the default) and ``docs/results/ppo_equivalence/`` (the numpy path).

For each seed, the default experiment's coverage and Splat-RL (iteration 1) policies are trained
twice, with the candidate ``ppo.implementation`` (``--candidate``: c, the default, or numpy) and
``sb3`` (SB3's arithmetic bit for bit), on the same upstream stages (the seed's dataset, coarse GS model and reward map: nothing
upstream of ``train_policy`` reads ``ppo``), then rolled out as the experiment does. Paired over
seeds, per policy kind: the evaluation return (50 episodes from random starts,
``train_policy``'s ``metrics.json``), and of the deterministic 31-capture rollout the captures
made, the ΔV used and the mean pre-capture PSNR of its captures (``captures.csv``).

    python workflow/scripts/ppo_equivalence.py run --seeds 0 1 2 3 4 [--cores 2] [--candidate numpy]   # Snakemake, results/
    python workflow/scripts/ppo_equivalence.py collect --to docs/results/ppo_equivalence_c [--candidate numpy]
    python workflow/scripts/ppo_equivalence.py summarise docs/results/ppo_equivalence_c   # runs.csv -> summary

``collect`` also writes ``study.json`` (not a ``splatrl record`` RECORD.json: the study keeps no stage folders). ``summarise`` is a pure function of ``runs.csv`` (``tests/test_ppo_equivalence_record.py``
recomputes it from the record and compares).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[2]
KINDS = {"coverage": "coverage", "splatrl": "splatrl_1"}  # policy kind: its job suffix in the plan
REFERENCE = "sb3"
CANDIDATES = ("numpy", "c")
"""``ppo.implementation`` values compared with :data:`REFERENCE` (one per record)."""
RECORDS = {"numpy": ROOT / "docs" / "results" / "ppo_equivalence", "c": ROOT / "docs" / "results" / "ppo_equivalence_c"}
"""Each candidate's record (``collect --to``), against :data:`REFERENCE`."""
METRICS = {  # column: (what, relative criterion applies)
    "eval_return": ("mean evaluation return (50 episodes)", True),
    "rollout_captures": ("captures of the 31-capture rollout", False),
    "rollout_delta_v": ("ΔV of the rollout [m/s]", False),
    "rollout_psnr_pre": ("mean pre-capture PSNR of the rollout's captures [dB]", False),
}
RUN_COLUMNS = ["kind", "seed", "implementation", *METRICS, "train_cpu_s", "train_key", "rollout_key"]
"""``train_cpu_s``: the train_policy stage's own CPU seconds (``timings.json``; training and its
50-episode evaluations), measured on a machine shared with other work: not part of the summary."""
RETURN_TOLERANCE = 0.05  # each mean return within 5 % of SB3's


def _config(seed: int, implementation: str) -> dict:
    from splatrl.config import deep_update
    from splatrl.pipeline import load_config

    return deep_update(load_config([ROOT / "config" / "config.yaml"]),
                       {"seed": int(seed), "ppo": {"implementation": implementation}})  # fmt: skip


def _jobs(seed: int, implementation: str) -> dict:
    from splatrl.pipeline import plan

    jobs = plan(_config(seed, implementation))
    return {kind: (jobs[f"train_policy_{v}"], jobs[f"rollout_{v}"]) for kind, v in KINDS.items()}


def _implementations(candidate: str) -> tuple[str, str]:
    if candidate not in CANDIDATES:
        raise SystemExit(f"ppo_equivalence: --candidate must be one of {CANDIDATES}, got {candidate!r}")
    return candidate, REFERENCE


def run(seeds: list[int], cores: int, candidate: str = "c") -> None:
    """One Snakemake run per seed and implementation, targets the two policies' rollout folders."""
    from study_run import snakemake_jobs  # beside this script (run as a script, its folder is on sys.path)

    for seed in seeds:
        for impl in _implementations(candidate):
            snakemake_jobs([roll for _, roll in _jobs(seed, impl).values()], {"ppo": {"implementation": impl}},
                           f"ppo_equivalence_{impl}", seed, cores, f"ppo_equivalence: seed {seed} {impl}")  # fmt: skip


def collect(seeds: list[int], dest: Path, results: Path, candidate: str = "c") -> pd.DataFrame:
    """``runs.csv``: one row per policy kind, seed and implementation, from the stage folders."""
    from splatrl.core.stagefiles import read_stage_json, verify_stage_folder

    rows = []
    impls = _implementations(candidate)
    for seed in seeds:
        for impl in impls:
            for kind, (train, roll) in _jobs(seed, impl).items():
                tdir, rdir = results / train.stage / train.key, results / roll.stage / roll.key
                verify_stage_folder(tdir), verify_stage_folder(rdir)
                ev = read_stage_json(tdir / "metrics.json", "train_policy's evaluation", ("policy",))["policy"]
                rm = read_stage_json(rdir / "metrics.json", "the rollout's metrics", ("n_captures", "delta_v_used"))
                caps = pd.read_csv(rdir / "captures.csv")
                cpu = read_stage_json(tdir / "timings.json", "train_policy's timings", ("stage_cpu_s",))["stage_cpu_s"]
                rows.append({"kind": kind, "seed": seed, "implementation": impl, "eval_return": ev["mean_return"],
                             "rollout_captures": rm["n_captures"], "rollout_delta_v": rm["delta_v_used"],
                             "rollout_psnr_pre": float(caps["psnr_pre"].mean()) if len(caps) else math.nan,
                             "train_cpu_s": cpu, "train_key": train.key, "rollout_key": roll.key})  # fmt: skip
    df = pd.DataFrame(rows, columns=RUN_COLUMNS)
    dest.mkdir(parents=True, exist_ok=True)
    df.to_csv(dest / "runs.csv", index=False, float_format="%.10g")
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    cpu = next((l.split(":", 1)[1].strip() for l in Path("/proc/cpuinfo").read_text().splitlines()
                if l.startswith("model name")), "unknown")  # fmt: skip
    (dest / "study.json").write_text(json.dumps({
        "commit": commit, "seeds": seeds, "implementations": list(impls), "kinds": KINDS, "cpu": cpu,
        "command": f"python workflow/scripts/ppo_equivalence.py run --seeds {' '.join(map(str, seeds))}"
                   + f" --candidate {candidate}",
    }, indent=2) + "\n")  # fmt: skip
    return df


def candidate_of(runs: pd.DataFrame) -> str:
    """The implementation a record's runs compare with :data:`REFERENCE`."""
    found = sorted(set(runs["implementation"]) - {REFERENCE})
    if len(found) != 1 or found[0] not in CANDIDATES or REFERENCE not in set(runs["implementation"]):
        raise ValueError(f"ppo_equivalence: runs must hold {REFERENCE} and one of {CANDIDATES}, got "
                         f"{sorted(set(runs['implementation']))}")  # fmt: skip
    return found[0]


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """Per kind and metric: the two means, the paired difference candidate − sb3 (the candidate:
    :func:`candidate_of`, numpy or c; columns ``mean_<candidate>``, ``mean_sb3``) with its 95 % t
    interval and t-test p (``splatrl.stats.seeds.paired_tests``), whether the interval includes 0
    and, for the return, whether the candidate's mean is within 5 % of SB3's."""
    from splatrl.stats.seeds import paired_tests

    cand = candidate_of(runs)
    out = []
    for kind in KINDS:
        sub = runs[runs["kind"] == kind]
        wide = {impl: sub[sub["implementation"] == impl].set_index("seed").sort_index() for impl in (cand, REFERENCE)}
        seeds = sorted(set(wide[cand].index) & set(wide[REFERENCE].index))
        for metric, (what, relative) in METRICS.items():
            a, b = wide[cand].loc[seeds, metric].to_numpy(float), wide[REFERENCE].loc[seeds, metric].to_numpy(float)
            t = paired_tests(a - b, 0.95)
            row = {"kind": kind, "metric": metric, "n_seeds": len(seeds), f"mean_{cand}": a.mean(), "mean_sb3": b.mean(),
                   "diff_mean": (a - b).mean(), "ci_low": t["ci_low"], "ci_high": t["ci_high"], "ttest_p": t["ttest_p"],
                   "ci_includes_0": bool(t["ci_low"] <= 0 <= t["ci_high"]) if t["nonzero"] else True}  # fmt: skip
            row["rel_diff"] = row["diff_mean"] / abs(row["mean_sb3"]) if row["mean_sb3"] else math.nan
            row["within_5pct"] = bool(abs(row["rel_diff"]) <= RETURN_TOLERANCE) if relative else None
            out.append(row)
    return pd.DataFrame(out)


def write_summary(dest: Path) -> pd.DataFrame:
    runs = pd.read_csv(dest / "runs.csv")
    s = summarise(runs)
    cand = candidate_of(runs)
    s.to_csv(dest / "summary.csv", index=False, float_format="%.6g")
    lines = [f"| kind | metric | seeds | {cand} | sb3 | {cand} − sb3 [95 % CI] | t p | CI ∋ 0 | within 5 % |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in s.itertuples():
        w = "" if r.within_5pct is None or (isinstance(r.within_5pct, float) and math.isnan(r.within_5pct)) else ("yes" if r.within_5pct else "**no**")
        lines.append(f"| {r.kind} | {r.metric} | {r.n_seeds} | {getattr(r, f'mean_{cand}'):.4g} | {r.mean_sb3:.4g} | {r.diff_mean:+.3g} "
                     f"[{r.ci_low:+.3g}, {r.ci_high:+.3g}] | {r.ttest_p:.3g} | {'yes' if r.ci_includes_0 else '**no**'} | {w} |")  # fmt: skip
    (dest / "summary.md").write_text("\n".join(lines) + "\n")
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    r.add_argument("--cores", type=int, default=2)
    r.add_argument("--candidate", default="c", help=f"the implementation compared with sb3: {CANDIDATES}")
    c = sub.add_parser("collect")
    c.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    c.add_argument("--to", type=Path, required=True)
    c.add_argument("--results", type=Path, default=ROOT / "results")
    c.add_argument("--candidate", default="c", help=f"the implementation compared with sb3: {CANDIDATES}")
    s = sub.add_parser("summarise")
    s.add_argument("record", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "run":
        run(args.seeds, args.cores, args.candidate)
    elif args.cmd == "collect":
        collect(args.seeds, args.to, args.results, args.candidate)
        print(write_summary(args.to).to_string())
    else:
        print(write_summary(args.record).to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
