"""Stage ``sweep_summary``: statistics of Table 1 over the seeds of a sweep.

Inputs: ``table1_seed<s>`` for every seed ``s`` of ``sweep.seeds`` (at least 2), each a finished
``table1`` stage folder with ``table1.csv``. Reads ``cfg["sweep"]``
(:class:`splatrl.stats.config.SweepConfig`). Writes

* ``summary.csv``: per metric and model, mean, std, median, IQM and bootstrap intervals of the IQM
  and the mean over seeds (:func:`splatrl.stats.seeds.model_statistics`);
* ``comparisons.csv``: per paired comparison (A − B) and metric, the mean difference and its
  interval, wins/losses/ties, win rate, Wilcoxon p, probability of improvement, and a sentence;
* ``paired_differences.csv``: the per-seed values and differences behind each comparison;
* ``primary_both_ways.csv``: each comparison on the primary metric with short seeds left out and
  with every seed (each model with the images it really got);
* ``seed_values.csv``: every seed's value of every (model, metric), long format;
* ``image_sets.csv`` and ``image_tracking.csv`` (when the seeds' folders have capture-set
  tables): the capture sets' image quantities over seeds, and how their paired differences track
  the metrics' (:mod:`splatrl.stats.captures`);
* ``summary.md``: the tables a reader can quote, one sentence per comparison and the image
  diagnostics;
* ``sweep_summary.png`` / ``.pdf``: per-seed points with IQM and interval, per metric and model
  (:func:`splatrl.plots.stats.plot_sweep`);
* ``paired_differences.png`` / ``.pdf``: per comparison and metric, the seeds' paired differences
  and their mean with its t interval, signed so that up favours A
  (:func:`splatrl.plots.stats.plot_paired`).
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from splatrl.core.io import write_json
from splatrl.core.stagefiles import METRICS_FILE, TABLE1_FILE
from splatrl.stats.captures import markdown as image_markdown
from splatrl.stats.captures import read_capture_sets, set_statistics, tracking
from splatrl.stats.config import SweepConfig
from splatrl.stats.seeds import (METRIC_LABELS, METRICS, fmt, primary_both_ways, read_seed_tables,
                                 smallest_wilcoxon_p, summarise, unmatched)

SUMMARY_FILE = "summary.csv"
COMPARISONS_FILE = "comparisons.csv"
BOTH_WAYS_FILE = "primary_both_ways.csv"
"""The primary comparisons with short seeds left out and with every seed (:func:`primary_both_ways`)."""
PAIRED_FILE = "paired_differences.csv"
SEED_VALUES_FILE = "seed_values.csv"
CAPTURE_COUNTS_FILE = "captures.csv"
"""Captures per Table 1 row and seed (:func:`capture_counts`; not a capture set's ``captures.csv``)."""
IMAGE_SETS_FILE = "image_sets.csv"
"""Per capture set and image quantity, its mean and SD over seeds (:func:`splatrl.stats.captures.set_statistics`)."""
IMAGE_TRACKING_FILE = "image_tracking.csv"
"""Per comparison and image quantity, its paired difference and its correlation over seeds with
the metrics' (:func:`splatrl.stats.captures.tracking`)."""
SUMMARY_MD = "summary.md"
FIGURE_FILE = "sweep_summary.png"
"""The figure (:func:`splatrl.plots.stats.plot_sweep`; a PDF beside it)."""
PAIRED_FIGURE_FILE = "paired_differences.png"
"""The paired comparisons' figure (:func:`splatrl.plots.stats.plot_paired`; a PDF beside it)."""
ROLE_RE = re.compile(r"^table1_seed(\d+)$")


def seed_inputs(inputs: dict[str, Path]) -> tuple[dict[int, Path], dict[int, str]]:
    """(seed -> folder, seed -> role) of the ``table1_seed<s>`` inputs; ValueError naming a role
    that is not of that form, or when fewer than 2 seeds are given."""
    folders, roles = {}, {}
    for role, folder in inputs.items():
        m = ROLE_RE.match(role)
        if not m:
            raise ValueError(f"sweep_summary: input role {role!r} is not table1_seed<integer>")
        folders[int(m.group(1))], roles[int(m.group(1))] = Path(folder), role
    if len(folders) < 2:
        raise ValueError(f"sweep_summary needs inputs table1_seed<s> for at least 2 seeds, got {sorted(inputs)}")
    return folders, roles


def _f(v, digits: int = 4) -> str:
    return fmt(v, digits)


def capture_counts(folders: dict[int, Path]) -> pd.DataFrame:
    """Captures per Table 1 row (index) and seed (columns) from each seed's ``table1.csv``; rows
    without captures (coarse, ground-truth floor) are left out."""
    cols = {}
    for seed, folder in sorted(folders.items()):
        t = pd.read_csv(Path(folder) / TABLE1_FILE).set_index("row")
        cols[seed] = t["captures"]
    counts = pd.DataFrame(cols)
    return counts[(counts.fillna(0) > 0).any(axis=1)]


def captures_markdown(counts: pd.DataFrame) -> list[str]:
    """The captures table of ``summary.md``, saying which seeds fell short of the others' count."""
    lines = ["## Captures per seed", "",
             "Images each refined model was trained on beyond the coarse set. A count below the row's "
             "largest is a rollout short of its budget (rollout.shortfall: record): that seed's model had "
             "fewer images, which favours the other side of any comparison it enters.", "",
             "| Model | " + " | ".join(f"seed {s}" for s in counts.columns) + " |",
             "|---|" + "---|" * len(counts.columns)]  # fmt: skip
    short = []
    for row, vals in counts.iterrows():
        full = vals.max()
        lines.append(f"| {row} | " + " | ".join("–" if pd.isna(v) else (f"**{int(v)}**" if v < full else f"{int(v)}")
                                                for v in vals) + " |")  # fmt: skip
        short += [f"{row} at seed {s} ({int(v)} of {int(full)})" for s, v in vals.items() if pd.notna(v) and v < full]
    lines += ["", ("Short of the budget: " + "; ".join(short) + ".") if short else "Every seed used the full budget.", ""]
    return lines


def summary_markdown(models: pd.DataFrame, comps: pd.DataFrame, seeds: list[int], cfg: SweepConfig,
                     counts: pd.DataFrame | None = None, excluded: list[tuple[int, str]] = (),
                     images: list[str] = (), both: pd.DataFrame | None = None) -> str:  # fmt: skip
    """``summary.md``: the per-model table of each metric, the comparison tables, the sentences,
    (with ``counts``) the captures per seed and ``images``, the lines of the image diagnostics
    (:func:`splatrl.stats.captures.markdown`); ``excluded`` lists the (seed, row) values left out
    as short of their budget (:func:`splatrl.stats.seeds.unmatched`)."""
    n = len(seeds)
    pct = f"{100 * cfg.confidence:g}%"
    lines = [f"# Seed sweep: {n} seeds ({', '.join(map(str, seeds))})", "",
             f"Each seed is one whole experiment (dataset, coarse model, policies, refinements, meshes). IQM = "
             f"interquartile mean (rliable; the 25% trimmed mean, with {n} seeds the mean of the middle "
             f"{n - 2 * int(0.25 * n)}) with a {pct} percentile-bootstrap interval over seeds "
             f"({cfg.bootstrap_reps} resamples, scipy.stats.bootstrap); means and mean paired differences have "
             f"{pct} Student-t intervals (their coverage is measured in the test suite: 95 % on normal data, "
             f"93-94 % on a skewed one at 5-10 seeds, where a percentile bootstrap covers 84-90 %). Distances are "
             f"divided by the span D; lower is better for distances and ΔV, higher for F-score, "
             f"completeness and PSNR.", "",
             f"**Primary metric: {METRIC_LABELS[cfg.primary_metric]}.** Each paired comparison is decided on it by "
             f"a two-sided paired t-test at {cfg.significance:g}; every other metric is secondary, its t-test and "
             f"Wilcoxon p-values Holm-adjusted within the comparison (family-wise error {cfg.significance:g}). "
             f"MDE: the smallest true paired difference the seeds run detect with 80 % power at "
             f"{cfg.significance:g}, from the measured SD of the differences.", ""]  # fmt: skip
    if excluded:
        lines += [f"**Unmatched budgets, left out:** " + "; ".join(f"{row} at seed {s}" for s, row in excluded)
                  + ". A model short of its image budget at a seed (its rollout ended short after the completion "
                  "rule, rollout.shortfall: record) is left out of that model's statistics and of every paired "
                  "comparison it enters at that seed; those comparisons have fewer seeds (column `excluded_seeds` "
                  "of comparisons.csv) and the captures table below lists the counts.", ""]  # fmt: skip
    else:
        lines += ["Every model had its full image budget at every seed: every comparison is matched.", ""]
    lo_p = smallest_wilcoxon_p(n)
    if lo_p >= cfg.significance:
        lines += [f"**With {n} seeds the smallest two-sided exact Wilcoxon signed-rank p is {lo_p:.4g}** "
                  f"(every seed agreeing), so the Wilcoxon test cannot reach {cfg.significance:g}; the paired t-test "
                  f"can, under its normality assumption.", ""]  # fmt: skip
    lines += ["## Per model", ""]
    for metric in METRICS:
        sub = models[models["metric"] == metric]
        if sub.empty:
            continue
        lower = bool(sub["lower_is_better"].iloc[0])
        lines += [f"### {METRIC_LABELS[metric]} ({'lower' if lower else 'higher'} is better)", "",
                  f"| Model | seeds | mean ± std | IQM | {pct} CI of IQM | {pct} CI of mean | min | max |",
                  "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in sub.itertuples(index=False):
            lines.append(f"| {r.method} | {r.n_seeds} | {_f(r.mean)} ± {_f(r.std, 2)} | {_f(r.iqm)} | "
                         f"[{_f(r.iqm_ci_low)}, {_f(r.iqm_ci_high)}] | [{_f(r.mean_ci_low)}, {_f(r.mean_ci_high)}] | "
                         f"{_f(r.min)} | {_f(r.max)} |")  # fmt: skip
        lines.append("")
    lines += ["## Paired comparisons (A − B, seed by seed)", "",
              "Win rate: share of seeds where the difference favours A. P(A better): rliable's probability of "
              "improvement over all pairs of seeds (0.5 = no tendency). t p: two-sided paired t-test; W p: "
              "two-sided Wilcoxon signed-rank (scipy, exact for small samples); Holm: adjusted over the secondary "
              "metrics (the primary's is its raw p). MDE: minimum detectable paired difference (80 % power).", ""]  # fmt: skip
    for comp, sub in comps.groupby("comparison", sort=False):
        a, b = sub["a"].iloc[0], sub["b"].iloc[0]
        la = models.loc[models["row"] == a, "method"].iloc[0]
        lb = models.loc[models["row"] == b, "method"].iloc[0]
        lines += [f"### {la} − {lb}", "", f"| Metric | role | seeds | mean A − B | {pct} CI (t) | MDE | win rate (A) | "
                  f"W / L / T | t p | t p Holm | W p | W p Holm | P(A better) | {pct} CI |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in sub.itertuples(index=False):
            lines.append(f"| {METRIC_LABELS[r.metric]} | {r.role} | {r.n_seeds} | {_f(r.mean_diff)} | "
                         f"[{_f(r.diff_ci_low)}, {_f(r.diff_ci_high)}] | {_f(r.mde, 2)} | {r.win_rate:.2f} | "
                         f"{r.wins} / {r.losses} / {r.ties} | {_f(r.ttest_p, 3)} | {_f(r.ttest_p_holm, 3)} | "
                         f"{r.wilcoxon_p:.3g} | {r.wilcoxon_p_holm:.3g} | {r.poi:.2f} | "
                         f"[{_f(r.poi_ci_low, 2)}, {_f(r.poi_ci_high, 2)}] |")  # fmt: skip
        lines += [""] + [f"- {v}" for v in sub["verdict"]] + [""]
    if both is not None and len(both):
        lines += both_ways_markdown(both, models, pct)
    if counts is not None:
        lines += captures_markdown(counts)
    lines += list(images)
    return "\n".join(lines)


def both_ways_markdown(both: pd.DataFrame, models: pd.DataFrame, pct: str) -> list[str]:
    """The primary comparisons with short seeds left out and with every seed
    (:func:`splatrl.stats.seeds.primary_both_ways`)."""
    label = dict(zip(models["row"], models["method"]))
    metric = METRIC_LABELS[both["metric"].iloc[0]]
    lines = [f"## The primary comparisons two ways ({metric})", "",
             "Matched: a model short of its image budget at a seed is left out there (the rule above); all "
             "seeds: every seed, each model with the images it really got. Leaving a seed out conditions on what "
             "the policy did, so both are given.", "",
             f"| A − B | rule | seeds | left out | mean A − B | {pct} CI (t) | t p | W / L / T |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in both.itertuples(index=False):
        lines.append(f"| {label.get(r.a, r.a)} − {label.get(r.b, r.b)} | {r.rule} | {r.n_seeds} | "
                     f"{r.excluded_seeds or '–'} | {_f(r.mean_diff)} | [{_f(r.diff_ci_low)}, {_f(r.diff_ci_high)}] | "
                     f"{_f(r.ttest_p, 3)} | {r.wins} / {r.losses} / {r.ties} |")  # fmt: skip
    return lines + [""]


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``sweep_summary`` (see the module docstring)."""
    from splatrl.plots.stats import plot_paired, plot_sweep

    scfg = SweepConfig.from_dict(cfg["sweep"])
    folders, roles = seed_inputs(inputs)
    long = read_seed_tables(folders, roles)
    models, comps, paired = summarise(long, scfg.bootstrap_reps, scfg.confidence, scfg.bootstrap_seed,
                                      scfg.significance, scfg.primary_metric)  # fmt: skip
    out = Path(out)
    long.to_csv(out / SEED_VALUES_FILE, index=False, float_format="%.9g")
    models.to_csv(out / SUMMARY_FILE, index=False, float_format="%.6g")
    comps.to_csv(out / COMPARISONS_FILE, index=False, float_format="%.6g")
    paired.to_csv(out / PAIRED_FILE, index=False, float_format="%.9g")
    seeds = sorted(folders)
    counts = capture_counts(folders)
    counts.to_csv(out / CAPTURE_COUNTS_FILE, float_format="%.0f")
    caps = read_capture_sets(folders)
    set_stats, track = set_statistics(caps), tracking(caps, long)
    if not caps.empty:
        set_stats.to_csv(out / IMAGE_SETS_FILE, index=False, float_format="%.6g")
        track.to_csv(out / IMAGE_TRACKING_FILE, index=False, float_format="%.6g")
    both = primary_both_ways(long, scfg.bootstrap_reps, scfg.confidence, scfg.bootstrap_seed, scfg.significance,
                             scfg.primary_metric)  # fmt: skip
    both.to_csv(out / BOTH_WAYS_FILE, index=False, float_format="%.6g")
    (out / SUMMARY_MD).write_text(summary_markdown(models, comps, seeds, scfg, counts, unmatched(long),
                                                   image_markdown(set_stats, track, scfg.significance), both))  # fmt: skip
    plot_sweep(long, models, out / FIGURE_FILE, scfg.confidence)
    plot_paired(paired, comps, out / PAIRED_FIGURE_FILE, scfg.confidence, scfg.significance)
    write_json(out / METRICS_FILE, {"seeds": seeds, "n_seeds": len(seeds), "n_comparisons": int(len(comps)),
                                    "smallest_wilcoxon_p": smallest_wilcoxon_p(len(seeds))})  # fmt: skip
