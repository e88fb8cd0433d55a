"""What the images explain: the capture sets' image quantities over the seeds of a sweep, and, per
paired comparison of two models refined from one capture set each, how the seeds' differences in
those quantities track their differences in Table 1's metrics.

Each seed's ``table1`` folder holds ``capture_sets.csv`` (one row per capture set: its images' mean
lit fraction, withheld-wing fraction, lit-wing fraction, PSNR of the coarse model before refinement,
in-cone share...). A model's capture set is its single capture source (:data:`splatrl.design.MODELS`,
:data:`splatrl.design.CAPTURE_SOURCES`); a model refined from two sets (Splat-RL-62) has no single
set and is left out. Seeds where either model was short of its budget are left out of that
comparison, as in the paired statistics. These are diagnostics: Pearson r over seeds, with the
|r| a two-sided test at the sweep's significance needs, uncorrected for the many r shown.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from splatrl.core.stagefiles import CAPTURE_SETS_FILE
from splatrl.design import CAPTURE_SOURCES, MODELS, comparisons

QUANTITIES = {
    "in_cone_fraction": "in the withheld cone",
    "mean_lit_fraction": "lit fraction of the target",
    "mean_wing_fraction": "withheld wing in frame",
    "mean_wing_lit_fraction": "of it lit",
    "mean_psnr_pre": "coarse PSNR before [dB]",
}
"""``capture_sets.csv`` columns shown (per-image means over a set), with their labels."""
TRACKED = ("chamfer", "wing_completeness", "wing_chamfer")
"""Table 1 metrics whose paired differences are correlated with the image quantities'."""


def read_capture_sets(folders: dict[int, Path]) -> pd.DataFrame:
    """Long table (seed, set, quantity, value) of every seed folder's ``capture_sets.csv``; empty
    when no folder has one (a sweep of tables without capture-set tables). A folder without it
    when others have it, or a table without a :data:`QUANTITIES` column, raises naming the file."""
    have = {s: Path(f) / CAPTURE_SETS_FILE for s, f in folders.items() if (Path(f) / CAPTURE_SETS_FILE).is_file()}
    if not have:
        return pd.DataFrame(columns=["seed", "set", "quantity", "value"])
    lacking = sorted(set(folders) - set(have))
    if lacking:
        raise FileNotFoundError(f"{Path(folders[lacking[0]]) / CAPTURE_SETS_FILE} not found (seeds {lacking} have no "
                                f"capture-set table; the other seeds do)")  # fmt: skip
    parts = []
    for seed, path in sorted(have.items()):
        t = pd.read_csv(path)
        missing = [c for c in ("set", *QUANTITIES) if c not in t.columns]
        if missing:
            raise KeyError(f"{path}: no column(s) {missing}")
        long = t.melt(id_vars="set", value_vars=list(QUANTITIES), var_name="quantity", value_name="value")
        parts.append(long.assign(seed=seed))
    return pd.concat(parts, ignore_index=True)[["seed", "set", "quantity", "value"]]


def set_of(model: str) -> str | None:
    """The capture-set label (``capture_sets.csv``'s ``set``) a model is refined from, or None
    when it has none or more than one."""
    caps = MODELS[model].captures
    return CAPTURE_SOURCES[caps[0]].label if len(caps) == 1 else None


def set_statistics(caps: pd.DataFrame) -> pd.DataFrame:
    """Per capture set and quantity: seeds, mean and SD over seeds."""
    g = caps.groupby(["set", "quantity"], sort=False)["value"]
    return g.agg(n_seeds="count", mean="mean", sd="std").reset_index()


def critical_r(n: int, significance: float) -> float:
    """The |Pearson r| over ``n`` pairs a two-sided t-test of r = 0 needs at ``significance``."""
    if n < 3:
        return math.nan
    t = stats.t.ppf(1.0 - significance / 2.0, n - 2)
    return float(t / math.sqrt(n - 2 + t * t))


def tracking(caps: pd.DataFrame, long: pd.DataFrame) -> pd.DataFrame:
    """Per comparison A − B of two single-set models (:func:`splatrl.design.comparisons` order) and
    quantity: the seeds used, the mean and SD of the quantity's paired difference (A's set − B's),
    and per :data:`TRACKED` metric the Pearson r over seeds of the two paired differences
    (``r_<metric>``; NaN under 3 seeds or with a constant difference). ``long``:
    :func:`splatrl.stats.seeds.read_seed_tables`'s table."""
    rows = []
    if caps.empty:
        return pd.DataFrame(rows)
    q = caps.pivot_table(index=["seed", "set"], columns="quantity", values="value")
    matched = long["matched"].astype(bool) if "matched" in long else pd.Series(True, index=long.index)
    vals = long[matched].pivot_table(index=["seed", "row"], columns="metric", values="value")
    for a, b in comparisons():
        sa, sb = set_of(a), set_of(b)
        if sa is None or sb is None:
            continue
        seeds = [s for s in sorted(caps["seed"].unique())
                 if all(k in q.index for k in ((s, sa), (s, sb))) and all(k in vals.index for k in ((s, a), (s, b)))]  # fmt: skip
        if not seeds:
            continue
        for quantity in QUANTITIES:
            dq = np.array([q.loc[(s, sa), quantity] - q.loc[(s, sb), quantity] for s in seeds], dtype=float)
            row = {"comparison": f"{a} - {b}", "a": a, "b": b, "set_a": sa, "set_b": sb, "quantity": quantity,
                   "n_seeds": len(seeds), "mean_diff": float(np.mean(dq)),
                   "sd_diff": float(np.std(dq, ddof=1)) if len(dq) > 1 else math.nan}  # fmt: skip
            for metric in TRACKED:
                dm = np.array([vals.loc[(s, a), metric] - vals.loc[(s, b), metric] for s in seeds], dtype=float)
                ok = np.isfinite(dq) & np.isfinite(dm)
                r = math.nan
                if ok.sum() >= 3 and np.ptp(dq[ok]) > 0 and np.ptp(dm[ok]) > 0:
                    r = float(np.corrcoef(dq[ok], dm[ok])[0, 1])
                row[f"r_{metric}"] = r
            rows.append(row)
    return pd.DataFrame(rows)


def markdown(set_stats: pd.DataFrame, track: pd.DataFrame, significance: float) -> list[str]:
    """The ``summary.md`` section: the sets' image quantities and, per comparison, the tracking."""
    from splatrl.stats.seeds import METRIC_LABELS

    if set_stats.empty:
        return []
    sets = list(dict.fromkeys(set_stats["set"]))
    s = set_stats.set_index(["set", "quantity"])
    lines = ["## What the images explain", "",
             "Per capture set, its images' means (mean ± SD over seeds; from each seed's `capture_sets.csv`):", "",
             "| set | " + " | ".join(QUANTITIES.values()) + " |", "|---|" + "---|" * len(QUANTITIES)]  # fmt: skip
    for name in sets:
        cells = []
        for qn in QUANTITIES:
            r = s.loc[(name, qn)] if (name, qn) in s.index else None
            cells.append("–" if r is None else f"{r['mean']:.3g} ± {r['sd']:.2g}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("")
    if track.empty:
        return lines
    n = int(track["n_seeds"].max())
    lines += [f"Per comparison A − B of models refined from one set each: the mean paired difference of each "
              f"quantity (A's set − B's) and the Pearson r over seeds between it and the paired difference of "
              f"a Table 1 metric (r > 0: where A's set has more of it, A − B of the metric is larger). With "
              f"{n} seeds, |r| ≥ {critical_r(n, significance):.2f} is significant at {significance:g} "
              f"(two-sided, uncorrected: a diagnostic, not a test of the claim).", ""]  # fmt: skip
    for name, g in track.groupby("comparison", sort=False):
        r0 = g.iloc[0]
        lines += [f"### {r0['set_a']} − {r0['set_b']} ({name}, {int(r0['n_seeds'])} seeds)", "",
                  "| quantity | mean A − B | SD | " + " | ".join(f"r with Δ {METRIC_LABELS[m]}" for m in TRACKED) + " |",
                  "|---|---|---|" + "---|" * len(TRACKED)]  # fmt: skip
        for r in g.itertuples(index=False):
            rs = " | ".join("–" if not np.isfinite(getattr(r, f"r_{m}")) else f"{getattr(r, f'r_{m}'):+.2f}"
                            for m in TRACKED)  # fmt: skip
            lines.append(f"| {QUANTITIES[r.quantity]} | {r.mean_diff:+.3g} | {r.sd_diff:.2g} | {rs} |")
        lines.append("")
    return lines
