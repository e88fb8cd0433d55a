"""Stage ``reward_model``: fit the Sun-conditioned SH MLP (eqs. 5–6) to a PSNR grid, score it and the
paper's alternatives (static SH, interpolation between per-context SH fits) on training and held-out
Sun contexts, and draw the polar heatmaps."""

from __future__ import annotations

import time
from pathlib import Path

from splatrl.core.io import write_json, write_timings
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.core.variants import RewardModelVariant
from splatrl.design import REWARD_FIELDS
from splatrl.reward.config import RewardModelConfig
from splatrl.reward.evaluate import fit_models, grid_eclipse_gate, load_psnr_grid, score_fields, split_grid
from splatrl.reward.fisher import FISHER_COLUMNS, FISHER_GRID_FILE
from splatrl.reward.geo import GEO_COLUMNS, GEO_GRID_FILE
from splatrl.reward.model import REWARD_MAP_FILE
from splatrl.reward.psnr import GRID_COLUMNS, GRID_FILE

FIT_REPORT_FILE = "fit_report.csv"
"""MSE and R² per method and split (:func:`splatrl.reward.evaluate.score_fields`)."""
FIT_REPORT_CONTEXT_FILE = "fit_report_per_context.csv"
FIT_REPORT_JSON = "fit_report.json"
"""The fit's settings, scores and training histories."""
FIELDS = {"psnr": (GRID_FILE, GRID_COLUMNS), "geometry": (GEO_GRID_FILE, GEO_COLUMNS),
          "fisher": (FISHER_GRID_FILE, FISHER_COLUMNS)}
"""Reward field (:data:`splatrl.design.REWARD_FIELDS`, :class:`RewardModelVariant`) -> the grid file
and columns it fits in the folder of its grid stage (``psnr``: the paper's eq. 10 reward;
``geometry``: the geometric error grid of splatrl-geo; ``fisher``: the information-gain grid of
splatrl-fisher, stage ``fisher_grid``)."""



def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``reward_model``: fit eqs. (5)–(6) to the variant's field, report, plot.

    Reads ``cfg["reward_model"]`` (:class:`RewardModelConfig`) and ``cfg["seed"]``; the input of
    the field's grid stage (:attr:`splatrl.design.RewardField.stage`: ``inputs["psnr_grid"]`` for
    ``psnr`` and ``geometry``, ``inputs["fisher_grid"]`` for ``fisher``) holds its grid file
    (:data:`FIELDS`) and ``grid_meta.json``. Writes
    ``reward_model.npz`` (load with :meth:`SunSHRewardMap.load`), ``fit_report.json`` and
    ``fit_report.csv`` (MSE and R² per method and split), ``fit_report_per_context.csv``,
    ``metrics.json``, ``timings.json`` (fit seconds per method) and the polar heatmaps
    ``reward_polar_heldout.png`` and ``reward_polar_all_contexts.png``.
    """
    from splatrl.plots.reward import plot_reward_polar

    t_start = time.perf_counter()
    mcfg = RewardModelConfig.from_dict(cfg["reward_model"])
    seed = int(cfg["seed"])
    field = RewardModelVariant.from_cfg(cfg, FIELDS).field
    role = REWARD_FIELDS[field].stage
    if role not in inputs:
        raise KeyError(f"reward_model (field {field!r}) needs input {role!r}, got {sorted(inputs)}")
    table = load_psnr_grid(inputs[role], *FIELDS[field])
    gate = grid_eclipse_gate(inputs[role], table)
    train, val = split_grid(table, mcfg.val_contexts)
    fields, infos = fit_models(train, mcfg, seed, gate, val)
    chosen = "sun_mlp+gate" if mcfg.eclipse_gate else "sun_mlp"
    out = Path(out)
    fields[chosen].save(out / REWARD_MAP_FILE)
    summary, per_ctx = score_fields(fields, {"train": train, "val": val})
    summary.to_csv(out / FIT_REPORT_FILE, index=False, float_format="%.6g")
    per_ctx.to_csv(out / FIT_REPORT_CONTEXT_FILE, index=False, float_format="%.6g")
    scores = {f"{row.method}/{row.split}": {"mse": row.mse, "r2": row.r2, "n": row.n} for row in summary.itertuples()}
    fit_s = {k: info["fit_s"] for k, info in infos.items()}
    write_json(
        out / FIT_REPORT_JSON,
        {
            "config": vars(mcfg),
            "seed": seed,
            "saved_model": chosen,
            "field": field,
            "eclipse_gate_sun_x": gate,
            "train_contexts": sorted(int(c) for c in train["context"].unique()),
            "val_contexts": mcfg.val_contexts,
            "scores": scores,
            "history": {k: info["history"] for k, info in infos.items()},
            "note": "MSE/R² of clipped predictions r̂ against the measured reward of eq. (10); on the train "
            "split, nearest/linear_context_sh are the per-context least-squares fits themselves; '+gate' "
            "variants give eclipse Sun directions zero coefficients and are fit to lit contexts only.",
        },
    )

    suffix = "+gate" if mcfg.eclipse_gate else ""
    other = "sun_mlp" if mcfg.eclipse_gate else "sun_mlp+gate"
    rows = [chosen, other, "linear_context_sh" + suffix, "static_sh" + suffix]
    shown = {k: fields[k] for k in rows if k in fields}
    contexts = sorted(int(c) for c in table["context"].unique())
    plot_reward_polar(table, mcfg.val_contexts or contexts[:4], shown, out / "reward_polar_heldout.png",
                      title="Reward on held-out Sun contexts: measured vs SH models")  # fmt: skip
    plot_reward_polar(table, contexts, {chosen: fields[chosen]}, out / "reward_polar_all_contexts.png",
                      title=f"Reward per Sun context: measured vs {chosen}")  # fmt: skip
    write_timings(out, {"fit_s": fit_s, "total_s": time.perf_counter() - t_start})
    write_json(out / METRICS_FILE, {"epochs": mcfg.epochs, "saved_model": chosen, "scores": scores})
