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

from splatrl.core.stagefiles import TABLE1_FILE
from splatrl.design import METRICS as METRIC_TABLE
from splatrl.design import comparisons, reference_comparisons

LOWER_IS_BETTER = {n: m.lower_is_better for n, m in METRIC_TABLE.items()}
"""table1.csv column -> True when a lower value is better (:data:`splatrl.design.METRICS`)."""
METRICS = tuple(METRIC_TABLE)
METRIC_LABELS = {n: m.label for n, m in METRIC_TABLE.items()}

COMPARISONS = comparisons()
"""Paired comparisons (A, B): statistics of A − B per seed (:func:`splatrl.design.comparisons`:
the paper's claim Splat-RL-31 − coverage-31 first, then the second iteration, then each model's
:attr:`~splatrl.design.Model.compare_with`, in the table's order)."""
REFERENCE_COMPARISONS = reference_comparisons()
"""Comparisons with the upper reference, made when the tables carry an ``oracle_31`` row."""


def read_seed_tables(tables: dict[int, Path], roles: dict[int, str] | None = None) -> pd.DataFrame:
    """Read each seed's ``table1.csv`` (``tables``: seed -> folder holding it, or the file).

    Returns a long table with columns ``seed``, ``row``, ``method``, ``metric``, ``value`` (NaN
    where the table has no value, e.g. the ground-truth floor's PSNR) and ``matched`` (False where
    the table's ``captures`` are below its ``budget``: a model short of its images at that seed). Raises FileNotFoundError /
    KeyError naming the input role (``roles``: seed -> role, for messages), the file and the
    missing column or row; every seed must hold the same rows.
    """
    if len(tables) < 2:
        raise ValueError(f"sweep statistics need at least 2 seeds, got {len(tables)} ({sorted(tables)})")
    roles = roles or {s: f"seed {s}" for s in tables}
    records, rows_of = [], {}
    for seed in sorted(tables):
        path = Path(tables[seed])
        path = path / TABLE1_FILE if path.is_dir() else path
        if not path.is_file():
            raise FileNotFoundError(f"{path} not found: input {roles[seed]!r} is not a finished table1 stage folder")
        table = pd.read_csv(path)
        missing = [c for c in ("row", "method", *METRICS) if c not in table.columns]
        if missing:
            raise KeyError(f"{path} (input {roles[seed]!r}) lacks column(s) {missing}")
        rows_of[seed] = list(table["row"])
        if {"captures", "budget"} <= set(table.columns):
            caps, budget = pd.to_numeric(table["captures"]), pd.to_numeric(table["budget"])
            matched = ~(caps < budget).fillna(False).to_numpy(bool)
        else:
            matched = np.ones(len(table), dtype=bool)
        for rec, ok in zip(table.itertuples(index=False), matched):
            for m in METRICS:
                v = getattr(rec, m)
                records.append((int(seed), rec.row, rec.method, m, float(v) if pd.notna(v) else math.nan, bool(ok)))
    first = min(rows_of)
    for seed, rows in rows_of.items():
        if set(rows) != set(rows_of[first]):
            raise KeyError(f"input {roles[seed]!r} has rows {sorted(rows)}, input {roles[first]!r} has "
                           f"{sorted(rows_of[first])}: every seed's table1 must hold the same models")  # fmt: skip
    return pd.DataFrame.from_records(records, columns=["seed", "row", "method", "metric", "value", "matched"])


def unmatched(long: pd.DataFrame) -> list[tuple[int, str]]:
    """(seed, row) pairs of :func:`read_seed_tables`'s long table whose model was short of its
    budget at that seed (sorted)."""
    if "matched" not in long:
        return []
    bad = long.loc[~long["matched"].astype(bool), ["seed", "row"]].drop_duplicates()
    return sorted((int(s), str(r)) for s, r in bad.itertuples(index=False))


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


def t_interval(x, confidence: float, axis: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """Student-t interval of the mean of ``x`` along ``axis`` (vectorised: any leading batch
    shape): mean ± t_{n-1, (1+c)/2} · s / √n. Exact for normal data; measured coverage at nominal
    95 % (``tests/test_stats.py``, 40,000 samples): 95.0 % at n = 5 and 10 on normal data, 93.2 % /
    93.7 % on gamma(4) (skewness 1), against 84 % / 90 % for the percentile bootstrap of the mean.
    NaN for fewer than 2 values."""
    from scipy import stats

    x = np.asarray(x, float)
    n = x.shape[axis]
    if n < 2:
        nan = np.full(np.delete(x.shape, axis if axis >= 0 else x.ndim + axis), math.nan)
        return nan, nan.copy()
    m = x.mean(axis=axis)
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(axis=axis, ddof=1) / math.sqrt(n)
    return m - half, m + half


def detectable_difference(sd: float, n: int, significance: float = 0.05, power: float = 0.8) -> float:
    """The smallest true paired mean difference a two-sided paired t-test at ``significance`` on
    ``n`` seeds detects with probability ``power``, for paired differences of standard deviation
    ``sd`` (noncentral t; NaN for n < 2 or sd not finite)."""
    from scipy import optimize, stats

    if n < 2 or not np.isfinite(sd):
        return math.nan
    if sd == 0:
        return 0.0
    df = n - 1
    crit = stats.t.ppf(1 - significance / 2, df)

    def gap(effect):  # power at standardised effect size ``effect`` minus the target
        nc = effect * math.sqrt(n)
        p = stats.nct.sf(crit, df, nc) + stats.nct.cdf(-crit, df, nc)
        return (1.0 if not np.isfinite(p) else p) - power  # far tails: scipy's NaN means power 1

    hi = 1.0
    while gap(hi) < 0:
        hi *= 2.0
    return float(optimize.brentq(gap, 0.0, hi, xtol=1e-10)) * float(sd)


def holm(pvalues) -> np.ndarray:
    """Holm's step-down adjustment of ``pvalues`` (family-wise error), in their order."""
    p = np.asarray(pvalues, float)
    order = np.argsort(p, kind="stable")
    adj = np.empty_like(p)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(p) - rank) * p[i]))
        adj[i] = running
    return adj


def model_statistics(values, reps: int, confidence: float, rng) -> dict:
    """Statistics of one (metric, model) over seeds: ``values`` [n_seeds] finite floats.

    Returns n_seeds, mean, std (ddof 1), median, iqm (rliable), iqm_ci_low/high (percentile
    bootstrap over seeds, ``reps`` resamples at ``confidence``), mean_ci_low/high (Student t,
    :func:`t_interval`), min, max.
    """
    x = np.asarray(values, float)
    iqm_lo, iqm_hi = _interval((x,), iqm_along, reps, confidence, rng, vectorized=True)
    mean_lo, mean_hi = (float(v) for v in t_interval(x, confidence))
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


def paired_tests(d, confidence: float) -> dict:
    """The tests of paired differences ``d`` [n] (finite floats), shared by every paired
    comparison of the project (:func:`compare`, ``stats.sensitivity.factor_effects``): n, sd,
    the Student-t interval of the mean (``ci_low``/``ci_high``, :func:`t_interval`; NaN below 2
    values), the two-sided one-sample t-test p (``ttest_p``: 1 when every difference is 0, 0 when
    they are identical and non-zero (no variance, a certain sign), NaN for one value) and the exact
    two-sided Wilcoxon signed-rank p (``wilcoxon_p``: 1 when every difference is 0, NaN without
    values), and ``nonzero`` (the count of non-zero differences)."""
    from scipy import stats

    d = np.asarray(d, float)
    n = int(len(d))
    nonzero = int(np.sum(d != 0))
    sd = float(np.std(d, ddof=1)) if n > 1 else math.nan
    lo, hi = (float(v) for v in t_interval(d, confidence)) if n >= 2 else (math.nan, math.nan)
    if n == 0:
        w_p = math.nan
    else:
        w_p = 1.0 if nonzero == 0 else float(stats.wilcoxon(d, alternative="two-sided").pvalue)
    if nonzero == 0 and n:
        t_p = 1.0
    elif n < 2:
        t_p = math.nan
    elif sd == 0:
        t_p = 0.0
    else:
        t_p = float(stats.ttest_1samp(d, 0.0).pvalue)
    return {"n": n, "sd": sd, "ci_low": lo, "ci_high": hi, "ttest_p": t_p, "wilcoxon_p": w_p, "nonzero": nonzero}


def compare(a, b, lower_is_better: bool, reps: int, confidence: float, rng) -> dict:
    """Paired comparison A − B over seeds: ``a``, ``b`` [n_seeds] finite floats, seed by seed.

    Returns n_seeds, mean_a, mean_b, mean_diff (A − B, in the metric's units), median_diff, sd_diff,
    diff_ci_low/high (Student-t interval of the mean paired difference, :func:`t_interval`: its
    coverage is measured, a percentile bootstrap's under-covers at these n), ttest_p (two-sided
    paired t-test; 1 when every difference is 0), mde (:func:`detectable_difference` at 80 % power
    and the 5 % level from the measured sd), wins / losses / ties
    (seeds where the difference favours A / B / neither), win_rate (wins / n_seeds),
    wilcoxon_p (two-sided; 1 when every difference is 0), min_p (the smallest p the non-zero
    differences could give), poi (rliable's P(A better than B), on negated values when lower is
    better) with poi_ci_low/high (independent bootstrap of A's and B's seeds, as rliable does).
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"compare: a and b must be paired [n_seeds] arrays, got {a.shape} and {b.shape}")
    d = a - b
    sign = -1.0 if lower_is_better else 1.0  # "better" = larger after this sign
    wins, losses = int(np.sum(sign * d > 0)), int(np.sum(sign * d < 0))
    ga, gb = sign * a, sign * b
    poi_lo, poi_hi = _interval((ga, gb), poi_along, reps, confidence, rng, vectorized=True)
    t = paired_tests(d, confidence)
    n, sd = t["n"], t["sd"]
    return {"n_seeds": n, "mean_a": float(np.mean(a)), "mean_b": float(np.mean(b)), "mean_diff": float(np.mean(d)),
            "median_diff": float(np.median(d)), "sd_diff": sd, "diff_ci_low": t["ci_low"], "diff_ci_high": t["ci_high"],
            "ttest_p": t["ttest_p"], "mde": detectable_difference(sd, n), "wins": wins,
            "losses": losses, "ties": n - wins - losses, "win_rate": wins / n if n else math.nan,
            "wilcoxon_p": t["wilcoxon_p"], "min_p": smallest_wilcoxon_p(t["nonzero"]), "poi": _poi(ga, gb),
            "poi_ci_low": poi_lo, "poi_ci_high": poi_hi}  # fmt: skip


def fmt(v, digits: int = 4) -> str:
    """``v`` with ``digits`` significant digits for the summaries' tables; "–" for None or non-finite."""
    return "–" if v is None or not np.isfinite(v) else f"{v:.{digits}g}"


def _g(x: float) -> str:
    return "nan" if not np.isfinite(x) else f"{x:.3g}"


def verdict(label_a: str, label_b: str, metric: str, c: dict, significance: float) -> str:
    """One sentence on what comparison ``c`` (:func:`compare`, with ``role`` and ``p_test`` from
    :func:`summarise`) of A − B on ``metric`` supports, computed from its numbers: direction and
    consistency over seeds, the interval, the paired t-test p (Holm-adjusted for a secondary
    metric) against ``significance``, the Wilcoxon p beside it and, when the seeds cannot reach
    significance by Wilcoxon, that they cannot."""
    n = c["n_seeds"]
    what = f"{label_a} vs {label_b}, {METRIC_LABELS.get(metric, metric)}"
    if n < 2:
        return f"{what}: fewer than 2 seeds with both values, no comparison."
    if c["wins"] == 0 and c["losses"] == 0:
        return f"{what}: no difference in any of the {n} seeds (p = 1): the numbers support no difference."
    role = c.get("role", "primary")
    p_test = c.get("p_test", c.get("ttest_p", math.nan))
    better = label_a if c["wins"] >= c["losses"] else label_b
    k = max(c["wins"], c["losses"])
    which = "paired t-test" if role == "primary" else "paired t-test, Holm-adjusted over the secondary metrics"
    head = (f"{what} ({role}): {better} is better in {k} of {n} seeds (mean A − B = {_g(c['mean_diff'])}, "
            f"CI [{_g(c['diff_ci_low'])}, {_g(c['diff_ci_high'])}], P(A better) = {c['poi']:.2f}); "
            f"p = {_g(p_test)} ({which}; Wilcoxon p = {c['wilcoxon_p']:.3g}) over {n} seeds")  # fmt: skip
    if p_test < significance:
        return f"{head}: significant at {significance:g}."
    tail = f"{head}: not significant at {significance:g}"
    if np.isfinite(c.get("mde", math.nan)):
        tail += f"; the smallest difference these seeds detect with 80 % power is {_g(c['mde'])}"
    if c["min_p"] >= significance:
        nz = c["wins"] + c["losses"]
        tail += (f"; by Wilcoxon, {nz} non-zero differences cannot reach it (smallest two-sided exact p "
                 f"{c['min_p']:.4g})")  # fmt: skip
    elif k < n:
        tail += f"; the seeds disagree ({c['wins']} for {label_a}, {c['losses']} for {label_b}, {c['ties']} tied)"
    return tail + "."


def summarise(long: pd.DataFrame, reps: int, confidence: float, bootstrap_seed: int, significance: float,
              primary: str = "chamfer"):
    """All statistics of a sweep from :func:`read_seed_tables`'s long table.

    Returns (models, comparisons, paired): ``models`` one row per (metric, row) with at least one
    finite value (:func:`model_statistics` plus metric, row, method, lower_is_better);
    ``comparisons`` one row per (comparison, metric) (:func:`compare` plus a, b, metric,
    lower_is_better, verdict); ``paired`` one row per (comparison, metric, seed) with value_a,
    value_b, difference (A − B) and favours ("a", "b" or "tie"). Comparisons whose rows the
    tables lack are left out; :data:`REFERENCE_COMPARISONS` are made when ``oracle_31`` is present.

    A value whose model was short of its budget at that seed (``matched`` False, see
    :func:`read_seed_tables`) is left out of the model's statistics and of every comparison the
    row enters at that seed (never compared as if matched); ``models`` gets ``n_excluded`` and
    ``comparisons`` ``excluded_seeds`` (the seeds left out, space-separated, "" for none).

    ``primary`` is the metric each comparison is decided on (``role`` "primary": its paired t-test
    p as it is); the other metrics are ``role`` "secondary", their t-test and Wilcoxon p-values
    Holm-adjusted within the comparison (``ttest_p_holm``, ``wilcoxon_p_holm``; the primary's
    equal its raw p). ``p_test`` is the p the verdict uses.
    """
    if primary not in METRICS:
        raise ValueError(f"primary metric {primary!r} is not one of {list(METRICS)}")
    labels = dict(zip(long["row"], long["method"]))
    short = unmatched(long)
    if short:
        long = long.copy()
        long.loc[~long["matched"].astype(bool), "value"] = math.nan
    short_at = {row: sorted(s for s, r in short if r == row) for row in set(long["row"])}
    rows = list(dict.fromkeys(long["row"]))
    models, comps, paired = [], [], []
    for metric in METRICS:
        wide = long[long["metric"] == metric].pivot(index="seed", columns="row", values="value")
        lower = LOWER_IS_BETTER[metric]
        for row in [r for r in rows if r in wide.columns]:  # a table may lack a metric (e.g. one metric's long)
            x = wide[row].to_numpy(float)
            x = x[np.isfinite(x)]
            if len(x):
                stats_ = model_statistics(x, reps, confidence, _rng(bootstrap_seed, "model", metric, row))
                models.append({"metric": metric, "row": row, "method": labels[row], "lower_is_better": lower, **stats_,
                               "n_excluded": len(short_at.get(row, []))})  # fmt: skip
        pairs = [p for p in COMPARISONS + REFERENCE_COMPARISONS if p[0] in wide.columns and p[1] in wide.columns]
        for a, b in pairs:
            both = wide[[a, b]].dropna()
            if both.empty:
                continue
            c = compare(both[a].to_numpy(float), both[b].to_numpy(float), lower, reps, confidence,
                        _rng(bootstrap_seed, "compare", metric, a, b))  # fmt: skip
            left_out = sorted(set(short_at.get(a, [])) | set(short_at.get(b, [])))
            comps.append({"comparison": f"{a} - {b}", "a": a, "b": b, "metric": metric, "lower_is_better": lower, **c,
                          "excluded_seeds": " ".join(map(str, left_out)),
                          "role": "primary" if metric == primary else "secondary"})  # fmt: skip
            for seed, va, vb in both.itertuples():
                d = va - vb
                fav = "tie" if d == 0 else ("a" if (d < 0) == lower else "b")
                paired.append({"comparison": f"{a} - {b}", "a": a, "b": b, "metric": metric, "seed": int(seed),
                               "value_a": va, "value_b": vb, "difference": d, "favours": fav})  # fmt: skip
    comps = pd.DataFrame(comps)
    if len(comps):
        comps["ttest_p_holm"], comps["wilcoxon_p_holm"] = comps["ttest_p"], comps["wilcoxon_p"]
        for _, idx in comps.groupby("comparison", sort=False).groups.items():
            sec = [i for i in idx if comps.at[i, "role"] == "secondary"]
            if sec:
                comps.loc[sec, "ttest_p_holm"] = holm(comps.loc[sec, "ttest_p"].to_numpy(float))
                comps.loc[sec, "wilcoxon_p_holm"] = holm(comps.loc[sec, "wilcoxon_p"].to_numpy(float))
        comps["p_test"] = comps["ttest_p_holm"]
        comps["verdict"] = [verdict(labels[r["a"]], labels[r["b"]], r["metric"], r, significance)
                            for r in comps.to_dict("records")]  # fmt: skip
    return pd.DataFrame(models), comps, pd.DataFrame(paired)


def primary_both_ways(long: pd.DataFrame, reps: int, confidence: float, bootstrap_seed: int, significance: float,
                      primary: str = "chamfer") -> pd.DataFrame:
    """Each paired comparison on the ``primary`` metric two ways: as :func:`summarise` decides it
    (a model short of its image budget at a seed left out there: ``rule`` "matched"), and with every
    seed, each model with the images it really got (``rule`` "all seeds"). Leaving a seed out
    conditions on what the policy did there (a rollout that fell short), so both are reported.
    One row per (comparison, rule) with :func:`compare`'s columns, ``excluded_seeds`` and the
    verdict."""
    everything = long[long["metric"] == primary].copy()
    matched = summarise(everything, reps, confidence, bootstrap_seed, significance, primary)[1]
    everything["matched"] = True
    every = summarise(everything, reps, confidence, bootstrap_seed, significance, primary)[1]
    out = []
    for rule, comps in (("matched", matched), ("all seeds", every)):
        if len(comps):
            out.append(comps.assign(rule=rule))
    if not out:
        return pd.DataFrame()
    both = pd.concat(out, ignore_index=True)
    order = {c: i for i, c in enumerate(dict.fromkeys(both["comparison"]))}
    return both.sort_values(["comparison", "rule"], key=lambda c: c.map(order) if c.name == "comparison" else
                            c.map({"matched": 0, "all seeds": 1}), kind="stable", ignore_index=True)  # fmt: skip

