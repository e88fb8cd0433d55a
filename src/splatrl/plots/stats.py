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
from splatrl.stats.sensitivity import KEY_METRICS, PRIMARY  # noqa: E402


def plot_sweep(long: pd.DataFrame, models: pd.DataFrame, path: Path, confidence: float) -> None:
    """``sweep_summary.png`` and ``.pdf``: one panel per metric; per model the seeds' values as
    points (one colour per seed, the same in every panel) and the IQM with its bootstrap interval."""
    metrics = [m for m in METRICS if m in set(models["metric"])]
    rows = list(dict.fromkeys(long["row"]))
    seeds = sorted(long["seed"].unique())
    colours = plt.get_cmap("tab10")
    ncol = 3
    nrow = math.ceil(len(metrics) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.3 * nrow), squeeze=False)
    offsets = np.linspace(-0.18, 0.18, len(seeds)) if len(seeds) > 1 else np.zeros(1)
    for ax, metric in zip(axes.flat, metrics):
        sub = models[models["metric"] == metric].set_index("row")
        shown = [r for r in rows if r in sub.index]
        vals = long[long["metric"] == metric]
        for i, row in enumerate(shown):
            for j, s in enumerate(seeds):
                v = vals[(vals["row"] == row) & (vals["seed"] == s)]["value"]
                if len(v) and np.isfinite(v.iloc[0]):
                    ax.plot(i + offsets[j], v.iloc[0], "o", ms=4, color=colours(j % 10), alpha=0.8,
                            label=f"seed {s}" if i == 0 else None)  # fmt: skip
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
    for ax in list(axes.flat)[len(metrics):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.suptitle(f"Table 1 over {len(seeds)} seeds: per-seed values (dots), IQM with {100 * confidence:g}% "
                 "bootstrap interval (diamond)", fontsize=11)  # fmt: skip
    fig.tight_layout(rect=(0, 0.05, 1, 0.96))
    path = Path(path)
    fig.savefig(path, dpi=120)
    fig.savefig(path.with_suffix(".pdf"), metadata={"CreationDate": None})  # no timestamp: reruns give the same bytes
    plt.close(fig)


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
    for i, metric in enumerate(KEY_METRICS):
        a = fig.add_subplot(grid[i // 2, 1 + i % 2])
        a.axhline(0.0, color="0.6", lw=0.8)
        if not prim.empty:
            g = prim[prim["metric"] == metric]
            d = seed_diffs[seed_diffs["metric"] == metric]
            a.scatter(d["mechanism"], d["advantage"], s=10, color="0.5", alpha=0.6, label="per seed")
            a.errorbar(g["mechanism"], g["advantage"], yerr=[g["advantage"] - g["advantage_ci_low"],
                       g["advantage_ci_high"] - g["advantage"]], fmt="o", color="tab:red", capsize=3,
                       label="mean, Student-t interval")  # fmt: skip
            for r in g.itertuples():
                a.annotate(r.setting, (r.mechanism, r.advantage), fontsize=7, xytext=(4, 3), textcoords="offset points")
        else:
            a.text(0.5, 0.5, "no setting ran", ha="center", va="center", transform=a.transAxes)
        a.set_xlabel("mechanism number")
        a.set_ylabel(f"advantage, {METRIC_LABELS[metric]}")
        a.set_title(f"Splat-RL-31 vs coverage-31: {METRIC_LABELS[metric]}", fontsize=9)
        if i == 0 and not prim.empty:
            a.legend(fontsize=7)
    fig.suptitle("Sensitivity study: where Splat-RL's advantage holds (positive = Splat-RL better)")
    fig.savefig(path, dpi=120)
    fig.savefig(Path(path).with_suffix(".pdf"), metadata={"CreationDate": None})
    plt.close(fig)
