"""Stage ``sensitivity_summary``: the sensitivity study (:mod:`splatrl.stats.sensitivity`) over the
settings of ``sensitivity.settings``: per setting its mechanism number and, for the settings that
ran, the paired Splat-RL − coverage statistics over seeds. Writes ``sensitivity.md``,
``settings.csv``, ``comparisons.csv``, ``seed_differences.csv``, ``correlations.csv``,
``factor_effects.csv`` (each setting's change of the advantage from the base, paired by seed),
``sensitivity.png``/``.pdf`` and ``metrics.json``."""

from __future__ import annotations

from pathlib import Path

from splatrl.core.io import write_json
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.stats.config import SweepConfig
from splatrl.stats.sensitivity import factor_effects, markdown, setting_inputs, study

SETTINGS_FILE = "settings.csv"
COMPARISONS_FILE = "comparisons.csv"
SEED_DIFFERENCES_FILE = "seed_differences.csv"
CORRELATIONS_FILE = "correlations.csv"
EFFECTS_FILE = "factor_effects.csv"
"""Per setting and metric, the change of Splat-RL's advantage from the base, paired by seed
(:func:`splatrl.stats.sensitivity.factor_effects`)."""
SENSITIVITY_MD = "sensitivity.md"
FIGURE_FILE = "sensitivity.png"
"""The figure (:func:`splatrl.plots.stats.plot_sensitivity`; a PDF beside it)."""


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``sensitivity_summary``. ``cfg["variant"]``: ``settings`` (name -> overlay), ``run``
    and ``seeds`` as planned; ``cfg["sweep"]``: the bootstrap settings; ``inputs``:
    ``table1_<name>_seed<s>`` and ``mechanism_<name>`` folders."""
    from splatrl.plots.stats import plot_sensitivity

    scfg = SweepConfig.from_dict(cfg["sweep"])
    variant = cfg["variant"]
    tables, mechs = setting_inputs(inputs)
    missing = sorted(set(variant["settings"]) - set(mechs))
    if missing:
        raise KeyError(f"sensitivity_summary: no mechanism_<name> input for setting(s) {missing}")
    settings_table, comps, diffs, corr = study(tables, mechs, variant["settings"], scfg.bootstrap_reps,
                                               scfg.confidence, scfg.bootstrap_seed, scfg.significance)  # fmt: skip
    out = Path(out)
    settings_table.to_csv(out / SETTINGS_FILE, index=False, float_format="%.6g")
    comps.to_csv(out / COMPARISONS_FILE, index=False, float_format="%.6g")
    diffs.to_csv(out / SEED_DIFFERENCES_FILE, index=False, float_format="%.9g")
    corr.to_csv(out / CORRELATIONS_FILE, index=False, float_format="%.6g")
    effects = factor_effects(diffs, scfg.confidence)
    effects.to_csv(out / EFFECTS_FILE, index=False, float_format="%.6g")
    (out / SENSITIVITY_MD).write_text(markdown(settings_table, comps, corr, list(variant["seeds"]),
                                               scfg.significance, effects))  # fmt: skip
    plot_sensitivity(settings_table, comps, diffs, out / FIGURE_FILE)
    write_json(out / METRICS_FILE, {"settings": list(variant["settings"]), "ran": sorted(tables),
                                    "seeds": list(variant["seeds"])})  # fmt: skip
