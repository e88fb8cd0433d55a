"""Figures of the seed statistics: the sweep summary (per-seed values and IQM intervals of every
Table 1 metric) and the sensitivity study (mechanism number per setting, Splat-RL's advantage
against it). The numbers come from :mod:`splatrl.stats`; these functions only draw them."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from splatrl.stats.seeds import METRIC_LABELS, METRICS  # noqa: E402
from splatrl.stats.sensitivity import KEY_METRICS, PRIMARY, advantage_sign  # noqa: E402


def _metric_panels(n: int, height: float):
    """A figure of ``n`` metric panels, 3 to a row: (fig, axes) with ``axes`` flat."""
    ncol = 3
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, height * nrow), squeeze=False)
    return fig, list(axes.flat)


def _seed_colour(j: int, n: int):
    """The colour of the ``j``-th of ``n`` seeds: tab10 up to 10 seeds, tab20 up to 20 (each seed
    its own colour), repeating beyond."""
    return plt.get_cmap("tab10")(j % 10) if n <= 10 else plt.get_cmap("tab20")(j % 20)


LEGEND_COLUMNS = 11
"""At most this many legend entries per row: a sweep of 20 seeds (and the interval's marker) gets
two rows inside the figure."""


def _seed_points(ax, x: float, values: dict, seeds: list, ms: float, alpha: float) -> None:
    """The seeds' values at ``x`` (spread a little, one colour per seed, the same in every panel)."""
    offsets = np.linspace(-0.18, 0.18, len(seeds)) if len(seeds) > 1 else np.zeros(1)
    for j, s in enumerate(seeds):
        v = values.get(s, math.nan)
        if np.isfinite(v):
            ax.plot(x + offsets[j], v, "o", ms=ms, color=_seed_colour(j, len(seeds)), alpha=alpha)


def _save_panels(fig, axes: list, n: int, seeds: list, title: str, path: Path) -> None:
    """Blank the unused panels, add the legend (every seed's colour, whether or not the first
    panel shows it, then the first panel's labelled markers) and ``title``, write ``path`` (PNG)
    and its PDF."""
    from matplotlib.lines import Line2D

    for ax in axes[n:]:
        ax.axis("off")
    handles = [Line2D([], [], ls="", marker="o", ms=4, color=_seed_colour(j, len(seeds))) for j in range(len(seeds))]
    labels = [f"seed {s}" for s in seeds]
    more, more_labels = axes[0].get_legend_handles_labels()
    entries = len(labels) + len(more_labels)
    rows = max(math.ceil(entries / LEGEND_COLUMNS), 1)
    ncol = max(math.ceil(entries / rows), 1)  # rows as full as they can be
    fig.legend(handles + more, labels + more_labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=11)
    legend_h = rows * 0.22 / fig.get_figheight()  # about 0.22 inch per legend row at fontsize 8
    fig.tight_layout(rect=(0, 0.01 + legend_h, 1, 0.96))
    path = Path(path)
    fig.savefig(path, dpi=120)
    fig.savefig(path.with_suffix(".pdf"), metadata={"CreationDate": None})  # no timestamp: reruns give the same bytes
    plt.close(fig)


def plot_sweep(long: pd.DataFrame, models: pd.DataFrame, path: Path, confidence: float) -> None:
    """``sweep_summary.png`` and ``.pdf``: one panel per metric; per model the seeds' values as
    points (one colour per seed, the same in every panel) and the IQM with its bootstrap interval."""
    metrics = [m for m in METRICS if m in set(models["metric"])]
    rows = list(dict.fromkeys(long["row"]))
    seeds = sorted(long["seed"].unique())
    fig, axes = _metric_panels(len(metrics), 3.3)
    for ax, metric in zip(axes, metrics):
        sub = models[models["metric"] == metric].set_index("row")
        shown = [r for r in rows if r in sub.index]
        vals = long[long["metric"] == metric]
        for i, row in enumerate(shown):
            v = vals[vals["row"] == row]
            _seed_points(ax, i, dict(zip(v["seed"], v["value"])), seeds, 4, 0.8)
            r = sub.loc[row]
            if np.isfinite(r["iqm_ci_low"]):
                ax.errorbar(i + 0.32, r["iqm"], yerr=[[r["iqm"] - r["iqm_ci_low"]], [r["iqm_ci_high"] - r["iqm"]]],
                            fmt="D", color="black", ms=5, capsize=3, label="IQM, CI" if i == 0 else None)  # fmt: skip
            else:
                ax.plot(i + 0.32, r["iqm"], "D", color="black", ms=5)
        lower = bool(sub["lower_is_better"].iloc[0])
        ax.set_title(f"{METRIC_LABELS[metric]} ({'lower' if lower else 'higher'} is better)", fontsize=10)
        ax.set_xticks(range(len(shown)))
        ax.set_xticklabels([r.replace("_", "-") for r in shown], rotation=30, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    _save_panels(fig, axes, len(metrics), seeds, f"Table 1 over {len(seeds)} seeds: per-seed values (dots), IQM with "
                 f"{100 * confidence:g}% bootstrap interval (diamond)", path)  # fmt: skip


def plot_paired(paired: pd.DataFrame, comparisons: pd.DataFrame, path: Path, confidence: float,
                significance: float) -> None:
    """``paired_differences.png`` and ``.pdf``: one panel per metric; per paired comparison A − B
    the seeds' differences as points and their mean with its Student-t interval, all signed so that
    up means A better (the advantage: A − B, or B − A where lower is better). A filled marker is a
    comparison significant at ``significance`` on that metric (the primary metric's raw paired-t p,
    a secondary metric's Holm-adjusted one, as in ``summary.md``); an open marker is not."""
    metrics = [m for m in METRICS if m in set(comparisons["metric"])]
    names = list(dict.fromkeys(comparisons["comparison"]))
    seeds = sorted(paired["seed"].unique())
    fig, axes = _metric_panels(len(metrics), 3.4)
    for ax, metric in zip(axes, metrics):
        comp = comparisons[comparisons["metric"] == metric].set_index("comparison")
        sign = advantage_sign(metric)
        ax.axhline(0.0, color="0.6", lw=0.8)
        shown = [c for c in names if c in comp.index]
        for i, name in enumerate(shown):
            d = paired[(paired["comparison"] == name) & (paired["metric"] == metric)]
            _seed_points(ax, i, dict(zip(d["seed"], sign * d["difference"])), seeds, 3.5, 0.75)
            r = comp.loc[name]
            mean, lo, hi = sign * r["mean_diff"], *sorted((sign * r["diff_ci_low"], sign * r["diff_ci_high"]))
            filled = bool(np.isfinite(r["p_test"]) and r["p_test"] < significance)
            if np.isfinite(lo):
                ax.errorbar(i + 0.32, mean, yerr=[[mean - lo], [hi - mean]], fmt="D", ms=5, capsize=3,
                            color="black", mfc="black" if filled else "white",
                            label=None if i else f"mean, {100 * confidence:g}% t interval")  # fmt: skip
        ax.set_title(f"advantage of A, {METRIC_LABELS[metric]}", fontsize=10)
        ax.set_xticks(range(len(shown)))
        ax.set_xticklabels([c.replace("_", "-").replace(" - ", " − ") for c in shown], rotation=30, ha="right",
                           fontsize=7)  # fmt: skip
        ax.grid(axis="y", alpha=0.3)
    _save_panels(fig, axes, len(metrics), seeds, f"Paired comparisons A − B over {len(seeds)} seeds, signed so that up "
                 f"= A better (filled: significant at {significance:g}, Holm over the secondary metrics)", path)  # fmt: skip


def plot_sensitivity(settings_table: pd.DataFrame, comparisons: pd.DataFrame, seed_diffs: pd.DataFrame, path: Path) -> None:
    """``sensitivity.png``/``.pdf``: left, the mechanism number of every setting (bar per setting,
    all vs in-cone); right, per key metric, Splat-RL's advantage (mean and interval, per-seed dots)
    against the mechanism number for the settings that ran."""
    fig = plt.figure(figsize=(15, 6.5), layout="constrained")
    grid = fig.add_gridspec(2, 3, width_ratios=[1.3, 1, 1])
    ax = fig.add_subplot(grid[:, 0])
    y = np.arange(len(settings_table))
    h = 0.27
    ax.barh(y - h, settings_table["mechanism"], height=h, label="P(admitted | wing lit), all views", color="tab:blue")
    ax.barh(y, settings_table["mechanism_in_cone"], height=h, label="the same, views in the withheld cone",
            color="tab:orange")  # fmt: skip
    ax.barh(y + h, settings_table["precision"], height=h, label="P(wing lit | admitted)", color="0.6")
    ax.set_yticks(y, [f"{n}{'' if ran else ' (not run)'}" for n, ran in zip(settings_table["setting"],
                                                                             settings_table["ran"])])  # fmt: skip
    ax.invert_yaxis()
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of (view, Sun) pairs")
    ax.set_title("Mechanism number per setting (geometry only)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=2, fontsize=8, frameon=False)
    prim = (comparisons[(comparisons["a"] == PRIMARY[0]) & (comparisons["b"] == PRIMARY[1])]
            if not comparisons.empty else comparisons)  # fmt: skip
    # settings with the same mechanism number (the same geometry) side by side, not on top of each other
    ran = list(dict.fromkeys(prim["setting"])) if not prim.empty else []
    mech = dict(zip(settings_table["setting"], settings_table["mechanism"]))
    span = max([mech[n] for n in ran], default=0.0) - min([mech[n] for n in ran], default=0.0)
    step = 0.02 * span if span > 0 else 0.005
    tie = {n: sum(1 for m in ran[:k] if np.isclose(mech[m], mech[n])) for k, n in enumerate(ran)}
    dx = {n: step * tie[n] for n in ran}
    # the x range spans the mechanism numbers with a margin, so that ties spread side by side do not
    # read as different mechanism numbers
    lo = min([mech[n] for n in ran], default=0.0)
    hi = max([mech[n] + dx[n] for n in ran], default=1.0)
    pad = max(0.15 * span, 0.03)
    for i, metric in enumerate(KEY_METRICS):
        a = fig.add_subplot(grid[i // 2, 1 + i % 2])
        a.axhline(0.0, color="0.6", lw=0.8)
        if not prim.empty:
            g = prim[prim["metric"] == metric]
            d = seed_diffs[seed_diffs["metric"] == metric]
            a.scatter(d["mechanism"] + d["setting"].map(dx).fillna(0.0), d["advantage"], s=10, color="0.5", alpha=0.6,
                      label="per seed")  # fmt: skip
            x = g["mechanism"] + g["setting"].map(dx).fillna(0.0)
            a.errorbar(x, g["advantage"], yerr=[g["advantage"] - g["advantage_ci_low"],
                       g["advantage_ci_high"] - g["advantage"]], fmt="o", color="tab:red", capsize=3,
                       label="mean, Student-t interval")  # fmt: skip
            for xi, r in zip(x, g.itertuples()):
                a.annotate(r.setting, (xi, r.advantage), fontsize=7, xytext=(4, 3), textcoords="offset points")
        else:
            a.text(0.5, 0.5, "no setting ran", ha="center", va="center", transform=a.transAxes)
        if ran:
            a.set_xlim(lo - pad, hi + pad)
        a.set_xlabel("mechanism number (ties side by side)", fontsize=8)
        a.set_ylabel(f"advantage, {METRIC_LABELS[metric]}")
        a.set_title(f"Splat-RL-31 vs coverage-31: {METRIC_LABELS[metric]}", fontsize=9)
        if i == 0 and not prim.empty:
            a.legend(fontsize=7)
    fig.suptitle("Sensitivity study: where Splat-RL's advantage holds (positive = Splat-RL better)")
    fig.savefig(path, dpi=120)
    fig.savefig(Path(path).with_suffix(".pdf"), metadata={"CreationDate": None})
    plt.close(fig)
