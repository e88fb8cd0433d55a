"""Stage ``sensitivity_summary``: the sensitivity study (:mod:`splatrl.stats.sensitivity`) over the
settings of ``sensitivity.settings``: per setting its mechanism number and, for the settings that
ran, the paired Splat-RL − coverage statistics over seeds. Writes ``sensitivity.md``,
``settings.csv``, ``comparisons.csv``, ``seed_differences.csv``, ``correlations.csv``,
``sensitivity.png``/``.pdf`` and ``metrics.json``."""

from __future__ import annotations

from pathlib import Path

from splatrl.core.io import write_json
from splatrl.stats.config import SweepConfig
from splatrl.stats.sensitivity import markdown, plot, setting_inputs, study


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``sensitivity_summary``. ``cfg["variant"]``: ``settings`` (name -> overlay), ``run``
    and ``seeds`` as planned; ``cfg["sweep"]``: the bootstrap settings; ``inputs``:
    ``table1_<name>_seed<s>`` and ``mechanism_<name>`` folders."""
    scfg = SweepConfig.from_dict(cfg["sweep"])
    variant = cfg["variant"]
    tables, mechs = setting_inputs(inputs)
    missing = sorted(set(variant["settings"]) - set(mechs))
    if missing:
        raise KeyError(f"sensitivity_summary: no mechanism_<name> input for setting(s) {missing}")
    settings_table, comps, diffs, corr = study(tables, mechs, variant["settings"], scfg.bootstrap_reps,
                                               scfg.confidence, scfg.bootstrap_seed, scfg.significance)  # fmt: skip
    out = Path(out)
    settings_table.to_csv(out / "settings.csv", index=False, float_format="%.6g")
    comps.to_csv(out / "comparisons.csv", index=False, float_format="%.6g")
    diffs.to_csv(out / "seed_differences.csv", index=False, float_format="%.9g")
    corr.to_csv(out / "correlations.csv", index=False, float_format="%.6g")
    (out / "sensitivity.md").write_text(markdown(settings_table, comps, corr, list(variant["seeds"]),
                                                 scfg.significance))  # fmt: skip
    plot(settings_table, comps, diffs, out / "sensitivity.png")
    write_json(out / "metrics.json", {"settings": list(variant["settings"]), "ran": sorted(tables),
                                      "seeds": list(variant["seeds"])})  # fmt: skip
