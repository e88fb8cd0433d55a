"""Scoring the Sun-conditioned SH map against its alternatives on a PSNR grid: loading, splits by Sun
context, the fits of every method, MSE/R² per split and context, and the eclipse gate of a grid."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from splatrl.core.stagefiles import read_stage_json, stage_file_error
from splatrl.reward.baselines import InterpolatedSH, StaticSH
from splatrl.reward.config import RewardModelConfig
from splatrl.reward.geo import GEO_GRID_FILE
from splatrl.reward.model import SHRewardMap, eclipse_sun_x, fit_sun_sh_reward_map, training_samples
from splatrl.reward.psnr import GRID_COLUMNS, GRID_FILE, GRID_META_FILE


def load_psnr_grid(path: Path, file: str = GRID_FILE, columns=GRID_COLUMNS) -> pd.DataFrame:
    """Read a ``psnr_grid.csv`` (a file, or a ``psnr_grid`` stage folder; ``file``/``columns``:
    another grid on the same lattice, e.g. :data:`splatrl.reward.geo.GEO_GRID_FILE` with
    :data:`~splatrl.reward.geo.GEO_COLUMNS`); checks its columns and that lit rows have a reward."""
    path = Path(path)
    if path.is_dir():
        path = path / file
    kind = "PSNR-grid" if file == GRID_FILE else "geometric-grid" if file == GEO_GRID_FILE else "grid"
    expected = f"a {kind} table (CSV with columns {', '.join(columns)})"
    try:
        table = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError) as e:  # EmptyDataError is a ValueError
        raise stage_file_error(path, expected, e) from e
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise stage_file_error(path, expected, f"missing column(s) {missing}")
    if table.empty:
        raise stage_file_error(path, expected, "it has no rows")
    table["eclipse"] = table["eclipse"].astype(bool)
    lit = ~table["eclipse"].to_numpy()
    bad = lit & ~np.isfinite(table["reward"].to_numpy(dtype=float))  # eclipse rows have NaN PSNR by design
    if bad.any():
        raise stage_file_error(path, expected + " with a finite reward in every lit row",
                               f"{int(bad.sum())} lit row(s) with a non-finite reward, first at row {int(np.argmax(bad))}")
    return table


def regression_scores(pred: np.ndarray, target: np.ndarray) -> dict:
    """MSE and R² = 1 - SSE/SST of ``pred`` against ``target`` ([N] each); R² is NaN if SST = 0."""
    pred = np.asarray(pred, float)
    target = np.asarray(target, float)
    sse = float(np.sum((pred - target) ** 2))
    sst = float(np.sum((target - target.mean()) ** 2)) if len(target) else 0.0
    return {
        "n": int(len(target)),
        "mse": sse / len(target) if len(target) else float("nan"),
        "r2": 1.0 - sse / sst if sst > 0 else float("nan"),
    }


def _arrays(table: pd.DataFrame):
    return (
        table[["sun_x", "sun_y", "sun_z"]].to_numpy(float),
        table[["view_x", "view_y", "view_z"]].to_numpy(float),
        table["reward"].to_numpy(float),
    )


def split_grid(table: pd.DataFrame, val_contexts) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(train, val) rows by Sun-context index; raises if a validation context is absent or none is left to train."""
    present = set(table["context"].unique().tolist())
    absent = sorted(set(val_contexts) - present)
    if absent:
        raise ValueError(f"reward_model.val_contexts {absent} are not in the PSNR grid (contexts {sorted(present)})")
    is_val = table["context"].isin(list(val_contexts))
    if is_val.all():
        raise ValueError(f"reward_model.val_contexts {sorted(val_contexts)} leave no Sun context to train on")
    return table[~is_val], table[is_val]


def fit_models(
    train: pd.DataFrame, config: RewardModelConfig, seed: int, eclipse_gate: float | None, val: pd.DataFrame | None = None
):
    """Fit the Sun-conditioned MLP and the paper's alternatives on ``train``, with and without the gate.

    Args:
        train, val: PSNR-grid rows to fit and to track in the MLP's history.
        config: the MLP's architecture and optimiser.
        seed: weight-initialisation seed.
        eclipse_gate: the Sun x-threshold of :func:`splatrl.reward.model.eclipse_sun_x`; the
            ``+gate`` variants use it, the others fit every sample as in the paper.

    Returns:
        (fields, infos): ``fields`` maps method → :class:`SHRewardMap`: ``sun_mlp`` (the paper's
        model), ``static_sh``, ``nearest_context_sh``, ``linear_context_sh`` (its alternatives), each
        also as ``<name>+gate``; ``infos`` maps ``sun_mlp`` / ``sun_mlp+gate`` to the training record
        of :func:`fit_sun_sh_reward_map`.
    """
    s, v, r = _arrays(train)
    val_arrays = _arrays(val) if val is not None and len(val) else None
    fields: dict[str, SHRewardMap] = {}
    infos = {}
    for suffix, gate in (("", None), ("+gate", eclipse_gate)):
        mlp, infos["sun_mlp" + suffix] = fit_sun_sh_reward_map(
            s, v, r, config, seed=seed, val=val_arrays, eclipse_gate=gate
        )
        fields["sun_mlp" + suffix] = mlp
        fields["static_sh" + suffix] = StaticSH.fit(s, v, r, config.degree, eclipse_gate=gate)
        fields["nearest_context_sh" + suffix] = InterpolatedSH.fit(s, v, r, config.degree, "nearest", gate)
        n_fit = len(np.unique(training_samples(s, v, r, gate)[0], axis=0))
        if n_fit >= 2:  # linear interpolation needs two contexts to blend
            fields["linear_context_sh" + suffix] = InterpolatedSH.fit(s, v, r, config.degree, "linear", gate)
    return fields, infos


def score_fields(fields: dict[str, SHRewardMap], splits: dict[str, pd.DataFrame]):
    """(summary, per_context) DataFrames of MSE/R² of the clipped predictions, per method and split."""
    summary, per_ctx = [], []
    for name, field in fields.items():
        for split, part in splits.items():
            if part.empty:
                continue
            s, v, r = _arrays(part)
            pred = field.reward(s, v)
            summary.append({"method": name, "split": split, **regression_scores(pred, r)})
            for ctx, idx in part.groupby("context").indices.items():
                per_ctx.append({"method": name, "split": split, "context": int(ctx), **regression_scores(pred[idx], r[idx])})
    return pd.DataFrame(summary), pd.DataFrame(per_ctx)


def grid_eclipse_gate(grid_dir: Path, table: pd.DataFrame) -> float:
    """The eclipse gate of the grid's orbit (from ``grid_meta.json``), checked against its eclipse flags."""
    meta_path = Path(grid_dir) / GRID_META_FILE
    meta = read_stage_json(meta_path, "the PSNR grid's settings (JSON with orbit.altitude_m)", ("orbit",))
    gate = eclipse_sun_x(float(meta["orbit"]["altitude_m"]))
    ctx = table.groupby("context").first()
    disagree = ctx.index[(ctx["sun_x"].to_numpy() < gate) != ctx["eclipse"].to_numpy()].tolist()
    if disagree:
        raise ValueError(
            f"{grid_dir}: eclipse flags of context(s) {disagree} disagree with the orbit's shadow test s_x < {gate:.4f}"
        )
    return gate
