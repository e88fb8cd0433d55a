"""What the captures add to a refined model's initial points, measured before a default is chosen:
``docs/results/capture_points/``.

For each seed, the default experiment's coverage-31 and Splat-RL-31 models are refined under each
``refine.capture_points`` setting (``sfm``: COLMAP's points from the captured images; ``depth``:
the captures' ground-truth depth, an oracle; ``none``: nothing), on the same rollouts (nothing
upstream of ``refine`` reads ``refine``), then meshed and measured as the experiment does. Per
(seed, model, setting): the captures' initial points (count; for sfm their share within 0.01 D of
the true surface, median distance, keypoints, verified pairs, track length, reprojection error),
Chamfer, HD95, wing completeness and in-cone PSNR (``metrics.json`` of the metrics stage).

    python workflow/scripts/capture_points_study.py run --seeds 0 1 2 [--cores 2]   # Snakemake, results/
    python workflow/scripts/capture_points_study.py collect --to docs/results/capture_points
    python workflow/scripts/capture_points_study.py summarise docs/results/capture_points   # runs.csv -> summary

``summarise`` is a pure function of ``runs.csv`` (``tests/test_capture_points_record.py``
recomputes it from the record and compares).
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[2]
MODELS = ("coverage_31", "splatrl_31")
SETTINGS = ("sfm", "depth", "none")
METRICS = ("chamfer", "hd95", "wing_completeness", "psnr_in_cone")
RUN_COLUMNS = ["seed", "model", "capture_points", "n_capture_points", "share_within_tol", "median_distance_D",
               "withheld_part_share", "keypoints_median", "keypoints_zero", "n_pairs", "n_verified_pairs",
               "track_length_mean", "reprojection_error_px_mean", *METRICS, "refine_key", "metrics_key"]  # fmt: skip


def _config(seed: int, setting: str) -> dict:
    from splatrl.config import deep_update
    from splatrl.pipeline import load_config

    return deep_update(load_config([ROOT / "config" / "config.yaml"]),
                       {"seed": int(seed), "refine": {"capture_points": setting}})  # fmt: skip


def _jobs(seed: int, setting: str) -> dict:
    from splatrl.pipeline import plan

    jobs = plan(_config(seed, setting))
    return {m: (jobs[f"refine_{m}"], jobs[f"metrics_{m}"]) for m in MODELS}


def run(seeds: list[int], cores: int) -> None:
    """Snakemake the metrics jobs of both models under every setting at every seed (one results/)."""
    from study_run import snakemake_jobs  # beside this script (run as a script, its folder is on sys.path)

    for seed in seeds:
        for setting in SETTINGS:
            snakemake_jobs([m for _, m in _jobs(seed, setting).values()], {"refine": {"capture_points": setting}},
                           f"capture_points_{setting}", seed, cores, f"capture_points: seed {seed} {setting}")  # fmt: skip


def collect(results: Path, seeds: list[int]) -> pd.DataFrame:
    """One row per (seed, model, setting) from the finished stage folders under ``results``."""
    from splatrl.core.stagefiles import read_stage_json

    rows = []
    for seed in seeds:
        for setting in SETTINGS:
            for model, (refine, metrics) in _jobs(seed, setting).items():
                m = read_stage_json(results / "metrics" / metrics.key / "metrics.json", "the metrics stage's metrics")
                cp = m.get("capture_points", {})
                kp = cp.get("keypoints_per_capture", {})
                rows.append({"seed": seed, "model": model, "capture_points": setting,
                             "n_capture_points": cp.get("n_points"), "share_within_tol": cp.get("share_within_tol"),
                             "median_distance_D": cp.get("median_distance_D"),
                             "withheld_part_share": cp.get("withheld_part_share"),
                             "keypoints_median": kp.get("median"), "keypoints_zero": kp.get("zero"),
                             "n_pairs": cp.get("n_pairs"), "n_verified_pairs": cp.get("n_verified_pairs"),
                             "track_length_mean": cp.get("track_length", {}).get("mean"),
                             "reprojection_error_px_mean": cp.get("reprojection_error_px", {}).get("mean"),
                             **{k: m[k] for k in METRICS}, "refine_key": refine.key, "metrics_key": metrics.key})  # fmt: skip
    return pd.DataFrame(rows, columns=RUN_COLUMNS)


ADVANTAGE_METRICS = {"chamfer": True, "hd95": True, "wing_completeness": False}
"""Metrics of the interaction, each with whether lower is better."""
CONTRASTS = (("depth", "sfm"), ("none", "sfm"), ("depth", "none"))
"""Setting pairs whose difference of Splat-RL-31's advantage is the init x policy interaction."""


def interaction(runs: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """Splat-RL-31's advantage over coverage-31 per setting (coverage − Splat-RL for a metric where
    lower is better, Splat-RL − coverage otherwise: positive means Splat-RL better) and its change
    between settings (:data:`CONTRASTS`: the init × policy interaction), each over the seeds that
    have both models under the settings involved: mean, Student-t interval, two-sided t-test and
    exact Wilcoxon p (:func:`splatrl.stats.seeds.paired_tests`), and the seeds with a positive
    value. One row per (metric, quantity)."""
    from splatrl.stats.seeds import paired_tests

    rows = []
    for metric, lower in ADVANTAGE_METRICS.items():
        wide = runs.pivot_table(index="seed", columns=["capture_points", "model"], values=metric)
        adv = {}
        for k in SETTINGS:
            if (k, "coverage_31") in wide and (k, "splatrl_31") in wide:
                d = wide[(k, "coverage_31")] - wide[(k, "splatrl_31")]
                adv[k] = (d if lower else -d).dropna()
        quantities = [(f"advantage {k}", adv[k]) for k in SETTINGS if k in adv]
        quantities += [(f"advantage {a} − advantage {b}", (adv[a] - adv[b]).dropna())
                       for a, b in CONTRASTS if a in adv and b in adv]  # fmt: skip
        for name, d in quantities:
            t = paired_tests(d.to_numpy(float), confidence)
            rows.append({"metric": metric, "quantity": name, "n": t["n"], "mean": float(d.mean()) if len(d) else np.nan,
                         "ci_low": t["ci_low"], "ci_high": t["ci_high"], "ttest_p": t["ttest_p"],
                         "wilcoxon_p": t["wilcoxon_p"], "positive": int((d > 0).sum())})  # fmt: skip
    return pd.DataFrame(rows)


def summarise(runs: pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """Per (model, setting) the mean over seeds of each column; per model and metric the paired
    differences sfm − depth and none − depth (mean, min, max over seeds); and the Splat-RL-31 −
    coverage-31 Chamfer difference per setting and seed. Returns (summary table, markdown)."""
    num = ["n_capture_points", "share_within_tol", "median_distance_D", "keypoints_median", "n_verified_pairs",
           *METRICS]  # fmt: skip
    table = runs.groupby(["model", "capture_points"], sort=False)[num].mean().reset_index()
    lines = ["# What the captures add to the refined models' initial points", "",
             f"Seeds {sorted(runs['seed'].unique().tolist())}; means over seeds (sfm: COLMAP's points from the "
             "captured images; depth: the captures' ground-truth depth, an oracle; none: nothing).", "",
             "| model | capture points | points | within 0.01 D | median dist / D | keypoints / capture | "
             "verified pairs | Chamfer | HD95 | wing compl. | PSNR in [dB] |", "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip

    def f(x, d):
        return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{d}f}"

    for r in table.itertuples():
        lines.append(f"| {r.model} | {r.capture_points} | {f(r.n_capture_points, 0)} | {f(r.share_within_tol, 2)} | "
                     f"{f(r.median_distance_D, 4)} | {f(r.keypoints_median, 1)} | {f(r.n_verified_pairs, 0)} | "
                     f"{f(r.chamfer, 4)} | {f(r.hd95, 4)} | {f(r.wing_completeness, 3)} | {f(r.psnr_in_cone, 2)} |")  # fmt: skip
    wide = runs.pivot_table(index=["seed", "model"], columns="capture_points", values="chamfer")
    lines += ["", "Chamfer / D per seed:", "", "| seed | model | " + " | ".join(SETTINGS) + " |",
              "|---|---|" + "---|" * len(SETTINGS)]  # fmt: skip
    for (seed, model), r in wide.iterrows():
        lines.append(f"| {seed} | {model} | " + " | ".join(f(r.get(s), 4) for s in SETTINGS) + " |")
    adv = runs[runs["model"] == "coverage_31"].set_index(["seed", "capture_points"])["chamfer"] - \
        runs[runs["model"] == "splatrl_31"].set_index(["seed", "capture_points"])["chamfer"]
    lines += ["", "Splat-RL-31's Chamfer advantage (coverage-31 − Splat-RL-31, / D; positive: Splat-RL better):", "",
              "| setting | " + " | ".join(f"seed {s}" for s in sorted(runs['seed'].unique())) + " | mean |",
              "|---|" + "---|" * (runs["seed"].nunique() + 1)]  # fmt: skip
    for s in SETTINGS:
        vals = adv.xs(s, level="capture_points").sort_index()
        lines.append(f"| {s} | " + " | ".join(f"{v:+.5f}" for v in vals) + f" | {vals.mean():+.5f} |")
    inter = interaction(runs)
    lines += ["", "The init × policy interaction: Splat-RL-31's advantage per setting (positive: Splat-RL better; "
              "for wing completeness Splat-RL − coverage) and its change between settings, over seeds, with the "
              "95 % Student-t interval, the two-sided t-test and exact Wilcoxon p, and the seeds where it is positive:",
              "", "| metric | quantity | seeds | mean | 95 % interval | t-test p | Wilcoxon p | positive |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in inter.itertuples():
        lines.append(f"| {r.metric} | {r.quantity} | {r.n} | {r.mean:+.5f} | [{r.ci_low:+.5f}, {r.ci_high:+.5f}] | "
                     f"{r.ttest_p:.3g} | {r.wilcoxon_p:.3g} | {r.positive} of {r.n} |")  # fmt: skip
    return table, "\n".join(lines) + "\n"


def write_summary(folder: Path, runs: pd.DataFrame) -> str:
    """``summary.csv``, ``summary.md`` and ``interaction.csv`` of ``runs`` in ``folder``; returns the markdown."""
    table, md = summarise(runs)
    table.to_csv(folder / "summary.csv", index=False, float_format="%.9g")
    interaction(runs).to_csv(folder / "interaction.csv", index=False, float_format="%.9g")
    (folder / "summary.md").write_text(md)
    return md


def merge_runs(path: Path, runs: pd.DataFrame, seeds: list[int]) -> tuple[pd.DataFrame, list[int]]:
    """``runs`` (the rows of ``seeds``) with the rows of every other seed already recorded in the
    ``runs.csv`` at ``path`` (kept as recorded, so a record resumed on a machine whose ``results/``
    holds only the new seeds keeps the earlier ones), in seed order; and the seeds the rows hold."""
    if Path(path).is_file():
        before = pd.read_csv(path)
        if list(before.columns) != RUN_COLUMNS:
            raise SystemExit(f"{path}: columns {list(before.columns)} are not this script's {RUN_COLUMNS}")
        kept = before[~before["seed"].isin(seeds)]
        if len(kept):  # the new rows as they read back from the file, so both halves have its dtypes
            fresh = pd.read_csv(io.StringIO(runs.to_csv(index=False, float_format="%.9g")))
            runs = pd.concat([kept, fresh], ignore_index=True)
    order = {(m, s): i for i, (m, s) in enumerate((m, s) for s in SETTINGS for m in MODELS)}
    rank = [order[(m, s)] for m, s in zip(runs["model"], runs["capture_points"])]
    runs = runs.assign(_rank=rank).sort_values(["seed", "_rank"], kind="stable").drop(columns="_rank")
    return runs.reset_index(drop=True), sorted(int(s) for s in runs["seed"].unique())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--seeds", type=int, nargs="+", required=True)
    r.add_argument("--cores", type=int, default=2)
    c = sub.add_parser("collect")
    c.add_argument("--to", type=Path, required=True)
    c.add_argument("--results", type=Path, default=ROOT / "results")
    c.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    s = sub.add_parser("summarise")
    s.add_argument("folder", type=Path)
    s.add_argument("--write", action="store_true", help="rewrite the folder's summary.csv, summary.md and "
                   "interaction.csv from its runs.csv")  # fmt: skip
    a = ap.parse_args()
    if a.cmd == "run":
        run(a.seeds, a.cores)
    elif a.cmd == "collect":
        a.to.mkdir(parents=True, exist_ok=True)
        runs, seeds = merge_runs(a.to / "runs.csv", collect(a.results, a.seeds), a.seeds)
        runs.to_csv(a.to / "runs.csv", index=False, float_format="%.9g")
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        (a.to / "study.json").write_text(json.dumps({"commit": commit, "seeds": seeds, "models": list(MODELS),
                                                     "settings": list(SETTINGS)}, indent=2))  # fmt: skip
        print(write_summary(a.to, runs))
    else:
        runs = pd.read_csv(a.folder / "runs.csv")
        print(write_summary(a.folder, runs) if a.write else summarise(runs)[1])


if __name__ == "__main__":
    main()
