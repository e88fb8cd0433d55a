"""The sensitivity study's statistics: per setting, Splat-RL against coverage over seeds, beside the
setting's geometric mechanism number (:mod:`splatrl.stats.mechanism`).

Each setting that ran gives, per seed, one Table 1 (``table1.csv``); :func:`splatrl.stats.seeds.summarise`
turns a setting's tables into its paired comparisons (A − B per seed, Student-t interval of the
mean difference, paired t-test and Wilcoxon p, win rate, probability of improvement). Here the comparisons of every
setting are joined with its mechanism number, and, over the settings that ran, the rank
correlation (``scipy.stats.spearmanr``) between the mechanism number and Splat-RL's advantage is
computed where at least 3 settings ran. The paper's explanation predicts a negative correlation:
the less of the useful (lit withheld-wing) geometry the coverage rule admits, the larger Splat-RL's
advantage. Advantage is signed so that positive favours Splat-RL whatever the metric's direction.
:func:`splatrl.plots.stats.plot_sensitivity` draws the study.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from splatrl.core.stagefiles import MECHANISM_FILE
from splatrl.design import COMPARISON_ORDER
from splatrl.stats.seeds import LOWER_IS_BETTER, METRIC_LABELS, fmt, paired_tests, read_seed_tables, summarise

KEY_METRICS = ("wing_chamfer", "psnr_in_cone", "wing_completeness", "chamfer")
"""Metrics the summary table and figure show (every metric is in the CSV)."""
MECH_KEYS = ("mechanism", "mechanism_in_cone", "precision", "wing_lit_share_of_pairs", "admitted_share")
"""Mechanism numbers (:func:`splatrl.stats.mechanism.mechanism_numbers`) carried into the tables."""
PRIMARY = COMPARISON_ORDER[0]
"""The comparison the study is about: Splat-RL-31 − coverage-31 at a matched budget."""

_TABLE_ROLE = re.compile(r"^table1_(?P<name>.+)_seed(?P<seed>\d+)$")
_MECH_ROLE = re.compile(r"^mechanism_(?P<name>.+)$")


def setting_inputs(inputs: dict[str, Path]) -> tuple[dict[str, dict[int, Path]], dict[str, Path]]:
    """Split a ``sensitivity_summary`` job's inputs into per-setting seed tables
    (``table1_<name>_seed<s>``) and mechanism folders (``mechanism_<name>``); other roles raise."""
    tables: dict[str, dict[int, Path]] = {}
    mechs: dict[str, Path] = {}
    for role, path in inputs.items():
        if m := _TABLE_ROLE.match(role):
            tables.setdefault(m["name"], {})[int(m["seed"])] = Path(path)
        elif m := _MECH_ROLE.match(role):
            mechs[m["name"]] = Path(path)
        else:
            raise KeyError(f"sensitivity_summary: unexpected input role {role!r}")
    missing = sorted(set(tables) - set(mechs))
    if missing:
        raise KeyError(f"sensitivity_summary: setting(s) {missing} have tables but no mechanism_<name> input")
    return tables, mechs


def read_mechanism(folder: Path, name: str) -> dict:
    path = Path(folder) / MECHANISM_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: input 'mechanism_{name}' is not a finished mechanism stage folder")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} (input 'mechanism_{name}') is not valid JSON: {e}") from e


def advantage_sign(metric: str) -> float:
    """+1 when a larger A − B favours A (Splat-RL), −1 when lower is better."""
    return -1.0 if LOWER_IS_BETTER[metric] else 1.0


def study(tables: dict[str, dict[int, Path]], mechs: dict[str, Path], settings: dict[str, dict], reps: int,
          confidence: float, bootstrap_seed: int, significance: float):  # fmt: skip
    """Statistics of the study. Returns (settings_table, comparisons, seed_diffs, correlations):

    * ``settings_table``: one row per setting (name, overlay as JSON, ran, n_seeds, the mechanism
      numbers);
    * ``comparisons``: :func:`splatrl.stats.seeds.summarise`'s comparisons of every setting that
      ran, with ``setting``, the mechanism numbers and ``advantage`` (mean difference signed so that
      positive favours A) and its interval;
    * ``seed_diffs``: the per-seed paired differences of the primary comparison, signed as advantage;
    * ``correlations``: per metric, Spearman's rho and p between the mechanism number and the
      primary comparison's advantage over the settings that ran (NaN with fewer than 3).
    """
    rows, comps, diffs = [], [], []
    order = sorted(settings, key=lambda n: (n != "default", n))  # the base first
    for name, overlay in ((n, settings[n]) for n in order):
        mech = read_mechanism(mechs[name], name)
        ran = name in tables
        rows.append({"setting": name, "overlay": json.dumps(overlay, sort_keys=True), "ran": ran,
                     "n_seeds": len(tables.get(name, {})), **{k: mech[k] for k in MECH_KEYS}})  # fmt: skip
        if not ran:
            continue
        roles = {s: f"table1_{name}_seed{s}" for s in tables[name]}
        long = read_seed_tables(tables[name], roles)
        _, c, paired = summarise(long, reps, confidence, bootstrap_seed, significance)
        c = c.assign(setting=name, **{k: mech[k] for k in MECH_KEYS})
        sign = c["metric"].map(advantage_sign)
        c["advantage"] = sign * c["mean_diff"]
        lo, hi = sign * c["diff_ci_low"], sign * c["diff_ci_high"]
        c["advantage_ci_low"], c["advantage_ci_high"] = np.minimum(lo, hi), np.maximum(lo, hi)
        comps.append(c)
        p = paired[(paired["a"] == PRIMARY[0]) & (paired["b"] == PRIMARY[1])].copy()
        p["advantage"] = p["metric"].map(advantage_sign) * p["difference"]
        diffs.append(p.assign(setting=name, mechanism=mech["mechanism"]))
    settings_table = pd.DataFrame(rows)
    comparisons = pd.concat(comps, ignore_index=True) if comps else pd.DataFrame()
    seed_diffs = pd.concat(diffs, ignore_index=True) if diffs else pd.DataFrame()
    return settings_table, comparisons, seed_diffs, correlations(comparisons)



def factor_effects(seed_diffs: pd.DataFrame, confidence: float) -> pd.DataFrame:
    """Does a setting change Splat-RL's advantage? Per setting other than ``default`` and per
    metric: over the seeds both ran (each with both models at their budget), the per-seed change
    of the primary comparison's advantage from the base (setting − default, paired by seed), its
    mean with a Student-t interval, the two-sided paired t-test p and the exact Wilcoxon p
    (uncorrected; :func:`splatrl.stats.seeds.paired_tests`, the tests of every paired comparison),
    and the mean advantages at those seeds. Empty without the base."""

    cols = ["setting", "metric", "n_seeds", "seeds", "advantage_default", "advantage_setting", "change",
            "change_ci_low", "change_ci_high", "ttest_p", "wilcoxon_p", "seeds_increased"]  # fmt: skip
    if seed_diffs.empty or "default" not in set(seed_diffs["setting"]):
        return pd.DataFrame(columns=cols)
    adv = seed_diffs.pivot_table(index=["metric", "seed"], columns="setting", values="advantage")
    out = []
    for name in [n for n in dict.fromkeys(seed_diffs["setting"]) if n != "default"]:
        for metric in dict.fromkeys(seed_diffs["metric"]):
            if metric not in adv.index.get_level_values(0):
                continue
            g = adv.loc[metric, ["default", name]].dropna()
            d = (g[name] - g["default"]).to_numpy(float)
            n = len(d)
            t = paired_tests(d, confidence)
            out.append({"setting": name, "metric": metric, "n_seeds": n, "seeds": " ".join(map(str, g.index)),
                        "advantage_default": float(g["default"].mean()) if n else math.nan,
                        "advantage_setting": float(g[name].mean()) if n else math.nan,
                        "change": float(d.mean()) if n else math.nan, "change_ci_low": t["ci_low"],
                        "change_ci_high": t["ci_high"], "ttest_p": t["ttest_p"], "wilcoxon_p": t["wilcoxon_p"],
                        "seeds_increased": int((d > 0).sum())})  # fmt: skip
    return pd.DataFrame(out, columns=cols)


def correlations(comparisons: pd.DataFrame) -> pd.DataFrame:
    """Spearman's rho (and its p) between ``mechanism`` and the primary comparison's ``advantage``
    per metric, over the settings that ran; NaN with fewer than 3 settings or a constant column."""
    from scipy import stats

    out = []
    if comparisons.empty:
        return pd.DataFrame(columns=["metric", "n_settings", "spearman_rho", "spearman_p"])
    prim = comparisons[(comparisons["a"] == PRIMARY[0]) & (comparisons["b"] == PRIMARY[1])]
    for metric, g in prim.groupby("metric", sort=False):
        x, y = g["mechanism"].to_numpy(float), g["advantage"].to_numpy(float)
        ok = np.isfinite(x) & np.isfinite(y)
        rho = p = math.nan
        if ok.sum() >= 3 and np.ptp(x[ok]) > 0 and np.ptp(y[ok]) > 0:
            r = stats.spearmanr(x[ok], y[ok])
            rho, p = float(r.statistic), float(r.pvalue)
        out.append({"metric": metric, "n_settings": int(ok.sum()), "spearman_rho": rho, "spearman_p": p})
    return pd.DataFrame(out)


def _f(v, digits: int = 3) -> str:
    return fmt(v, digits)


def _metric_cells(g: pd.DataFrame, cell) -> list[str]:
    """One table cell per :data:`KEY_METRICS` metric: ``cell(row)`` of ``g``'s row for it, or "–"."""
    cells = []
    for m in KEY_METRICS:
        r = g[g["metric"] == m]
        cells.append("–" if r.empty else cell(next(r.itertuples())))
    return cells


def markdown(settings_table: pd.DataFrame, comparisons: pd.DataFrame, corr: pd.DataFrame, seeds: list[int],
             significance: float, effects: pd.DataFrame | None = None) -> str:  # fmt: skip
    """``sensitivity.md``: the settings with their mechanism numbers, the primary comparison per
    setting and key metric, its verdicts, each setting's change of the advantage from the base
    (``effects``, :func:`factor_effects`), and the correlation with the mechanism number."""
    lines = ["# Sensitivity study", "",
             f"One factor at a time; each setting that ran is the whole experiment at seeds {seeds} (or, in a "
             "record's interim summary, at those of them recorded so far: column 'ran (seeds)'). "
             "Mechanism number = of the (view, Sun) pairs that see the withheld wing lit (in range), the fraction "
             "the coverage rule admits (geometry only). Advantage = Splat-RL-31 − coverage-31 signed so that "
             "positive favours Splat-RL; brackets: Student-t interval of the mean paired difference over seeds; p: "
             "two-sided paired t-test (W: Wilcoxon signed-rank); wins: seeds favouring Splat-RL.", "",
             "## Settings and mechanism numbers", "",
             "| setting | overlay | ran (seeds) | mechanism | in cone | P(wing lit \\| admitted) | wing-lit pairs |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in settings_table.itertuples():
        lines.append(f"| {r.setting} | `{r.overlay}` | {'yes' if r.ran else 'no'} ({r.n_seeds}) | {_f(r.mechanism)} | "
                     f"{_f(r.mechanism_in_cone)} | {_f(r.precision)} | {_f(r.wing_lit_share_of_pairs)} |")  # fmt: skip
    lines += ["", "## Splat-RL-31 − coverage-31 per setting", ""]
    if comparisons.empty:
        lines += ["No setting ran: only the mechanism numbers above were computed.", ""]
    else:
        prim = comparisons[(comparisons["a"] == PRIMARY[0]) & (comparisons["b"] == PRIMARY[1])]
        head = "| setting | mechanism | " + " | ".join(METRIC_LABELS[m] for m in KEY_METRICS) + " |"
        lines += [head, "|---|---|" + "---|" * len(KEY_METRICS)]
        for name, g in prim.groupby("setting", sort=False):
            cells = _metric_cells(g, lambda r: f"{_f(r.advantage)} [{_f(r.advantage_ci_low)}, {_f(r.advantage_ci_high)}], "
                                               f"p {_f(r.ttest_p)} (W {_f(r.wilcoxon_p)}), {int(r.wins)}/{int(r.n_seeds)}")  # fmt: skip
            lines.append(f"| {name} | {_f(g['mechanism'].iloc[0])} | " + " | ".join(cells) + " |")
        lines += ["", "### What each setting supports", ""]
        for r in prim[prim["metric"].isin(KEY_METRICS)].itertuples():
            lines.append(f"- **{r.setting}**: {r.verdict}")
        if effects is not None and not effects.empty:
            lines += ["", "## Does the setting change Splat-RL's advantage?", "",
                      "Per seed, the setting's advantage minus the base's (`default`) at that seed; mean over the "
                      "seeds both ran, Student-t interval, two-sided paired t p (W: Wilcoxon), seeds where the "
                      "setting increased the advantage. Uncorrected for the settings × metrics shown.", "",
                      "| setting | " + " | ".join(METRIC_LABELS[m] for m in KEY_METRICS) + " |",
                      "|---|" + "---|" * len(KEY_METRICS)]  # fmt: skip
            for name, g in effects.groupby("setting", sort=False):
                cells = _metric_cells(g, lambda r: f"{_f(r.advantage_default)} → {_f(r.advantage_setting)}: "
                                                   f"{_f(r.change)} [{_f(r.change_ci_low)}, {_f(r.change_ci_high)}], "
                                                   f"p {_f(r.ttest_p)} (W {_f(r.wilcoxon_p)}), "
                                                   f"{int(r.seeds_increased)}/{int(r.n_seeds)}")  # fmt: skip
                lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines += ["", "## Advantage against the mechanism number", ""]
        for r in corr.itertuples():
            if np.isfinite(r.spearman_rho):
                lines.append(f"- {METRIC_LABELS.get(r.metric, r.metric)}: Spearman rho = {r.spearman_rho:.2f} "
                             f"(p = {r.spearman_p:.3g}) over {r.n_settings} settings; the paper's explanation "
                             "predicts rho < 0.")  # fmt: skip
            else:
                lines.append(f"- {METRIC_LABELS.get(r.metric, r.metric)}: {r.n_settings} setting(s) ran with a "
                             "varying mechanism number; a rank correlation needs at least 3.")  # fmt: skip
    return "\n".join(lines) + "\n"
