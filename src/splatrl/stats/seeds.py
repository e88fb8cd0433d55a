"""Statistics over the seeds of a sweep, from maintained libraries (no hand-written resampling).

Each seed is one whole experiment; its Table 1 (``table1.csv`` of the ``table1`` stage: one row
per model, one column per metric) is one sample per (model, metric). Over the seeds this module
gives

* per (metric, model): mean, standard deviation, the interquartile mean (IQM, rliable's
  ``aggregate_iqm``: the 25 % trimmed mean) and percentile-bootstrap confidence intervals of the
  IQM and of the mean (``scipy.stats.bootstrap``, resampling seeds);
* per paired comparison A − B (e.g. ``splatrl_31 − coverage_31``) and metric: the per-seed
  differences, their mean with a bootstrap interval, the win rate (share of seeds where the
  difference favours A, respecting the metric's direction), the two-sided Wilcoxon signed-rank
  p-value (``scipy.stats.wilcoxon``, exact for small samples) and rliable's probability of
  improvement P(A better than B) (``rliable.metrics.probability_of_improvement``, a Mann–Whitney
  U statistic over all pairs of seeds) with an independent-resampling bootstrap interval, as
  rliable computes it;
* one sentence per comparison saying what the numbers support.

Why the bootstrap runs in scipy: rliable's ``StratifiedBootstrap`` (``rliable.library``) is
built on ``arch`` < 8, and every such ``arch`` fails to import with the project's pandas 3. With
one task per metric the stratified bootstrap over runs is the ordinary bootstrap over seeds, which
``scipy.stats.bootstrap`` (percentile method, rliable's default) computes; rliable supplies the
IQM and the probability of improvement.

Shapes: ``values`` arrays are [n_seeds] floats of one metric; lower is better for distances and
ΔV, higher for F-score, completeness and PSNR (:data:`LOWER_IS_BETTER`).
"""

from __future__ import annotations

import math
import zlib
from pathlib import Path

import numpy as np
import pandas as pd

TABLE_FILE = "table1.csv"
"""The per-seed input: the ``table1`` stage's table (columns ``row``, ``method`` and the metrics)."""

LOWER_IS_BETTER = {
    # table1.csv column -> True when a lower value is better
    "chamfer": True,  # Chamfer distance ÷ D
    "hd95": True,  # 95th-percentile Hausdorff distance ÷ D
    "hd": True,  # Hausdorff distance ÷ D
    "wing_chamfer": True,  # Chamfer distance on the withheld wing ÷ D
    "wing_completeness": False,  # share of withheld-wing points within the threshold
    "fscore": False,  # F-score at the metrics threshold
    "psnr_in_cone": False,  # held-out PSNR inside the withheld cone [dB]
    "psnr_out_cone": False,  # held-out PSNR outside it [dB]
    "delta_v_mps": True,  # ΔV used for the captures [m/s]
}
METRICS = tuple(LOWER_IS_BETTER)
METRIC_LABELS = {
    "chamfer": "Chamfer / D", "hd95": "HD95 / D", "hd": "HD / D", "wing_chamfer": "wing Chamfer / D",
    "wing_completeness": "wing completeness", "fscore": "F-score", "psnr_in_cone": "PSNR in cone [dB]",
    "psnr_out_cone": "PSNR out of cone [dB]", "delta_v_mps": "ΔV [m/s]",
}  # fmt: skip

COMPARISONS = (
    ("splatrl_31", "coverage_31"),  # the paper's claim: Splat-RL beats coverage at a matched budget
    ("splatrl_62", "splatrl_31"),  # does the second iteration help?
    ("coverage_31", "random_31"),  # does each policy beat 31 random views?
    ("splatrl_31", "random_31"),
    ("splatrl_62", "random_31"),
)
"""Paired comparisons (A, B): statistics of A − B per seed."""
REFERENCE_COMPARISONS = (("splatrl_31", "oracle_31"), ("coverage_31", "oracle_31"))
"""Comparisons with the upper reference, made when the tables carry an ``oracle_31`` row."""


def read_seed_tables(tables: dict[int, Path], roles: dict[int, str] | None = None) -> pd.DataFrame:
    """Read each seed's ``table1.csv`` (``tables``: seed -> folder holding it, or the file).

    Returns a long table with columns ``seed``, ``row``, ``method``, ``metric``, ``value`` (NaN
    where the table has no value, e.g. the ground-truth floor's PSNR). Raises FileNotFoundError /
    KeyError naming the input role (``roles``: seed -> role, for messages), the file and the
    missing column or row; every seed must hold the same rows.
    """
    if len(tables) < 2:
        raise ValueError(f"sweep statistics need at least 2 seeds, got {len(tables)} ({sorted(tables)})")
    roles = roles or {s: f"seed {s}" for s in tables}
    records, rows_of = [], {}
    for seed in sorted(tables):
        path = Path(tables[seed])
        path = path / TABLE_FILE if path.is_dir() else path
        if not path.is_file():
            raise FileNotFoundError(f"{path} not found: input {roles[seed]!r} is not a finished table1 stage folder")
        table = pd.read_csv(path)
        missing = [c for c in ("row", "method", *METRICS) if c not in table.columns]
        if missing:
            raise KeyError(f"{path} (input {roles[seed]!r}) lacks column(s) {missing}")
        rows_of[seed] = list(table["row"])
        for rec in table.itertuples(index=False):
            for m in METRICS:
                v = getattr(rec, m)
                records.append((int(seed), rec.row, rec.method, m, float(v) if pd.notna(v) else math.nan))
    first = min(rows_of)
    for seed, rows in rows_of.items():
        if set(rows) != set(rows_of[first]):
            raise KeyError(f"input {roles[seed]!r} has rows {sorted(rows)}, input {roles[first]!r} has "
                           f"{sorted(rows_of[first])}: every seed's table1 must hold the same models")  # fmt: skip
    return pd.DataFrame.from_records(records, columns=["seed", "row", "method", "metric", "value"])


def _rng(seed: int, *names: str) -> np.random.Generator:
    """A generator per (seed, names): intervals do not depend on the order they are computed in."""
    return np.random.default_rng([int(seed), *(zlib.crc32(n.encode()) for n in names)])


def _iqm(x: np.ndarray) -> float:
    """rliable's IQM of one sample ``x`` [n_seeds]."""
    from rliable import metrics

    return float(metrics.aggregate_iqm(np.asarray(x, float)[:, None]))


def iqm_along(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """The IQM of :func:`_iqm` (rliable's ``aggregate_iqm`` is ``scipy.stats.trim_mean(x, 0.25)``)
    along ``axis``, for the bootstrap's batches of resamples [..., n_seeds]."""
    from scipy import stats

    return stats.trim_mean(x, 0.25, axis=axis)


def _interval(samples: tuple, statistic, reps: int, confidence: float, rng, vectorized: bool, paired=False):
    """Percentile-bootstrap interval (low, high) of ``statistic`` over ``samples``; NaNs for
    fewer than 2 values."""
    from scipy import stats

    if min(len(s) for s in samples) < 2:
        return math.nan, math.nan
    res = stats.bootstrap(samples, statistic, n_resamples=int(reps), confidence_level=float(confidence),
                          method="percentile", vectorized=vectorized, paired=paired, rng=rng)  # fmt: skip
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def model_statistics(values, reps: int, confidence: float, rng) -> dict:
    """Statistics of one (metric, model) over seeds: ``values`` [n_seeds] finite floats.

    Returns n_seeds, mean, std (ddof 1), median, iqm (rliable), iqm_ci_low/high and
    mean_ci_low/high (percentile bootstrap over seeds, ``reps`` resamples at ``confidence``), min, max.
    """
    x = np.asarray(values, float)
    iqm_lo, iqm_hi = _interval((x,), iqm_along, reps, confidence, rng, vectorized=True)
    mean_lo, mean_hi = _interval((x,), np.mean, reps, confidence, rng, vectorized=True)
    return {"n_seeds": int(len(x)), "mean": float(np.mean(x)), "std": float(np.std(x, ddof=1)) if len(x) > 1 else math.nan,
            "median": float(np.median(x)), "iqm": _iqm(x), "iqm_ci_low": iqm_lo, "iqm_ci_high": iqm_hi,
            "mean_ci_low": mean_lo, "mean_ci_high": mean_hi, "min": float(np.min(x)), "max": float(np.max(x))}  # fmt: skip


def smallest_wilcoxon_p(n: int) -> float:
    """The smallest two-sided exact Wilcoxon signed-rank p-value ``n`` non-zero paired
    differences can give (all of one sign): 2 / 2**n (0.0625 for 5 seeds)."""
    return min(1.0, 2.0 / 2.0**n) if n > 0 else 1.0


def _poi(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's probability of improvement P(X > Y) of samples ``x``, ``y`` [n_seeds] (higher better)."""
    from rliable import metrics

    return float(metrics.probability_of_improvement(np.asarray(x, float)[:, None], np.asarray(y, float)[:, None]))


def poi_along(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """The probability of improvement of :func:`_poi` along ``axis`` for batches of resamples:
    rliable's statistic is the Mann–Whitney U of ``x`` over ``y`` ÷ (n_x n_y) (ties count half,
    so equal samples give 0.5), here from ``scipy.stats.mannwhitneyu`` over the whole batch."""
    import warnings

    from scipy import stats

    with warnings.catch_warnings():  # the (unused) asymptotic p of a constant resample is NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        u = stats.mannwhitneyu(x, y, alternative="greater", method="asymptotic", axis=axis).statistic
    return u / (np.shape(x)[axis] * np.shape(y)[axis])


def compare(a, b, lower_is_better: bool, reps: int, confidence: float, rng) -> dict:
    """Paired comparison A − B over seeds: ``a``, ``b`` [n_seeds] finite floats, seed by seed.

    Returns n_seeds, mean_a, mean_b, mean_diff (A − B, in the metric's units), median_diff,
    diff_ci_low/high (percentile bootstrap of the mean difference over seeds), wins / losses / ties
    (seeds where the difference favours A / B / neither), win_rate (wins / n_seeds),
    wilcoxon_p (two-sided; 1 when every difference is 0), min_p (the smallest p the non-zero
    differences could give), poi (rliable's P(A better than B), on negated values when lower is
    better) with poi_ci_low/high (independent bootstrap of A's and B's seeds, as rliable does).
    """
    from scipy import stats

    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"compare: a and b must be paired [n_seeds] arrays, got {a.shape} and {b.shape}")
    d = a - b
    sign = -1.0 if lower_is_better else 1.0  # "better" = larger after this sign
    wins, losses = int(np.sum(sign * d > 0)), int(np.sum(sign * d < 0))
    nonzero = int(np.sum(d != 0))
    p = 1.0 if nonzero == 0 else float(stats.wilcoxon(d, alternative="two-sided").pvalue)
    ga, gb = sign * a, sign * b
    poi_lo, poi_hi = _interval((ga, gb), poi_along, reps, confidence, rng, vectorized=True)
    lo, hi = _interval((d,), np.mean, reps, confidence, rng, vectorized=True)
    n = int(len(d))
    return {"n_seeds": n, "mean_a": float(np.mean(a)), "mean_b": float(np.mean(b)), "mean_diff": float(np.mean(d)),
            "median_diff": float(np.median(d)), "diff_ci_low": lo, "diff_ci_high": hi, "wins": wins,
            "losses": losses, "ties": n - wins - losses, "win_rate": wins / n if n else math.nan,
            "wilcoxon_p": p, "min_p": smallest_wilcoxon_p(nonzero), "poi": _poi(ga, gb),
            "poi_ci_low": poi_lo, "poi_ci_high": poi_hi}  # fmt: skip


def fmt(v, digits: int = 4) -> str:
    """``v`` with ``digits`` significant digits for the summaries' tables; "–" for None or non-finite."""
    return "–" if v is None or not np.isfinite(v) else f"{v:.{digits}g}"


def _g(x: float) -> str:
    return "nan" if not np.isfinite(x) else f"{x:.3g}"


def verdict(label_a: str, label_b: str, metric: str, c: dict, significance: float) -> str:
    """One sentence on what comparison ``c`` (:func:`compare`) of A − B on ``metric`` supports,
    computed from its numbers: direction and consistency over seeds, the Wilcoxon p against
    ``significance`` and, when the seeds cannot reach it, that they cannot."""
    n = c["n_seeds"]
    what = f"{label_a} vs {label_b}, {METRIC_LABELS.get(metric, metric)}"
    if n < 2:
        return f"{what}: fewer than 2 seeds with both values, no comparison."
    if c["wins"] == 0 and c["losses"] == 0:
        return f"{what}: no difference in any of the {n} seeds (p = 1): the numbers support no difference."
    better = label_a if c["wins"] >= c["losses"] else label_b
    k = max(c["wins"], c["losses"])
    head = (f"{what}: {better} is better in {k} of {n} seeds (mean A − B = {_g(c['mean_diff'])}, "
            f"P(A better) = {c['poi']:.2f}); p = {c['wilcoxon_p']:.3g} over {n} seeds")  # fmt: skip
    if c["wilcoxon_p"] < significance:
        return f"{head}: significant at {significance:g} (two-sided Wilcoxon signed-rank)."
    tail = f"{head}: not significant at {significance:g}"
    if c["min_p"] >= significance:
        nz = c["wins"] + c["losses"]
        tail += (f"; {nz} non-zero differences cannot reach it (the smallest two-sided exact Wilcoxon p is "
                 f"{c['min_p']:.4g}, when every seed agrees)")  # fmt: skip
        if k == nz:
            tail += ", and every seed agrees: as strong as this many seeds can show"
    elif k < n:
        tail += f"; the seeds disagree ({c['wins']} for {label_a}, {c['losses']} for {label_b}, {c['ties']} tied)"
    return tail + "."


def summarise(long: pd.DataFrame, reps: int, confidence: float, bootstrap_seed: int, significance: float):
    """All statistics of a sweep from :func:`read_seed_tables`'s long table.

    Returns (models, comparisons, paired): ``models`` one row per (metric, row) with at least one
    finite value (:func:`model_statistics` plus metric, row, method, lower_is_better);
    ``comparisons`` one row per (comparison, metric) (:func:`compare` plus a, b, metric,
    lower_is_better, verdict); ``paired`` one row per (comparison, metric, seed) with value_a,
    value_b, difference (A − B) and favours ("a", "b" or "tie"). Comparisons whose rows the
    tables lack are left out; :data:`REFERENCE_COMPARISONS` are made when ``oracle_31`` is present.
    """
    labels = dict(zip(long["row"], long["method"]))
    rows = list(dict.fromkeys(long["row"]))
    models, comps, paired = [], [], []
    for metric in METRICS:
        wide = long[long["metric"] == metric].pivot(index="seed", columns="row", values="value")
        lower = LOWER_IS_BETTER[metric]
        for row in rows:
            x = wide[row].to_numpy(float)
            x = x[np.isfinite(x)]
            if len(x):
                stats_ = model_statistics(x, reps, confidence, _rng(bootstrap_seed, "model", metric, row))
                models.append({"metric": metric, "row": row, "method": labels[row], "lower_is_better": lower, **stats_})
        pairs = [p for p in COMPARISONS + REFERENCE_COMPARISONS if p[0] in wide.columns and p[1] in wide.columns]
        for a, b in pairs:
            both = wide[[a, b]].dropna()
            if both.empty:
                continue
            c = compare(both[a].to_numpy(float), both[b].to_numpy(float), lower, reps, confidence,
                        _rng(bootstrap_seed, "compare", metric, a, b))  # fmt: skip
            comps.append({"comparison": f"{a} - {b}", "a": a, "b": b, "metric": metric, "lower_is_better": lower, **c,
                          "verdict": verdict(labels[a], labels[b], metric, c, significance)})  # fmt: skip
            for seed, va, vb in both.itertuples():
                d = va - vb
                fav = "tie" if d == 0 else ("a" if (d < 0) == lower else "b")
                paired.append({"comparison": f"{a} - {b}", "a": a, "b": b, "metric": metric, "seed": int(seed),
                               "value_a": va, "value_b": vb, "difference": d, "favours": fav})  # fmt: skip
    return pd.DataFrame(models), pd.DataFrame(comps), pd.DataFrame(paired)
