"""Stages ``psnr_grid`` and ``reward_model``.

``run_psnr_grid`` renders a trained GS model and the ground truth over the dataset's Sun contexts
× a Fibonacci lattice of full-sphere view directions and writes ``psnr_grid.csv`` (eqs. 9–10).
``run_reward_model`` fits the Sun-conditioned SH MLP (eqs. 5–6) to that table, scores it and the
paper's two alternatives (static SH, interpolation between per-context SH fits) on training and
held-out Sun contexts, and draws the polar heatmaps.
"""

from __future__ import annotations

import functools
import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from splatrl.gs import raster
from splatrl.reward.baselines import InterpolatedSH, StaticSH
from splatrl.reward.config import PSNRGridConfig, RewardModelConfig
from splatrl.reward.model import (
    SHRewardField,
    eclipse_sun_x,
    fit_sh_reward_model,
    training_samples,
)
from splatrl.reward.psnr import GRID_COLUMNS, compute_psnr_grid

GRID_FILE = "psnr_grid.csv"
GRID_META_FILE = "grid_meta.json"
MODEL_FILE = "reward_model.npz"


def _json_safe(x):
    """NaN/inf → None and numpy scalars → Python, recursively, so the JSON is standard."""
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _write_json(path: Path, doc: dict) -> None:
    path.write_text(json.dumps(_json_safe(doc), indent=2, allow_nan=False))


def gs_render_fn(model):
    """Adapt a :class:`splatrl.gs.model.GaussianModel` to the ``render_pred`` callable of the grid.

    Returns ``f(viewmat [4,4], K [3,3], width, height, sun_dir [3]) -> rgb numpy [H,W,3]``, rendered
    without autograd (the grid only measures).
    """
    import torch

    def render(viewmat, K, width, height, sun_dir):
        with torch.no_grad():
            rgb = model.render(viewmat, K, width, height, sun_dir)["rgb"]
        return rgb.detach().cpu().numpy() if hasattr(rgb, "detach") else np.asarray(rgb)

    return render


def run_psnr_grid(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``psnr_grid``: PSNR and reward of ``inputs["gs"]/model.pt`` per Sun context × view direction.

    Reads ``cfg["psnr_grid"]`` (:class:`PSNRGridConfig`) and ``cfg["render"]`` (ground-truth
    renderer options); ``inputs``: ``gs`` (folder with ``model.pt``), ``target``, ``dataset``
    (its ``meta.json`` gives the Sun contexts, camera distance, target radius and image size).
    Writes ``psnr_grid.csv`` (:data:`GRID_COLUMNS`), ``grid_meta.json`` (the dataset's orbit, which
    the reward model's eclipse gate needs, and the grid's settings) and ``metrics.json``.
    """
    from splatrl.gs.model import GaussianModel
    from splatrl.render import GroundTruthRenderer
    from splatrl.render.camera import fibonacci_sphere, look_at
    from splatrl.target import load_target

    t_start = time.perf_counter()
    gcfg = PSNRGridConfig.from_dict(cfg.get("psnr_grid"))
    meta = json.loads((Path(inputs["dataset"]) / "meta.json").read_text())
    width = gcfg.width or int(meta["width"])
    height = gcfg.height or int(meta["height"])
    gt = GroundTruthRenderer(load_target(inputs["target"]), **(cfg.get("render") or {}))
    model = GaussianModel.load(Path(inputs["gs"]) / "model.pt")

    def render_gt(viewmat, K, w, h, sun_dir):
        return gt.render(viewmat, K, w, h, sun_dir)["rgb"]

    camera = functools.partial(
        look_at, distance=float(meta["camera_distance"]), radius=float(meta["target_radius"]), width=width, height=height
    )
    with raster.render_threads():
        table, timing = compute_psnr_grid(
            gs_render_fn(model), render_gt, camera, meta["sun_contexts"], fibonacci_sphere(gcfg.n_views),
            width, height, gcfg.psnr_low_db, gcfg.psnr_high_db, progress=True,
        )  # fmt: skip
    out = Path(out)
    table.to_csv(out / GRID_FILE, index=False, float_format="%.9g")
    _write_json(
        out / GRID_META_FILE,
        {
            "orbit": meta["orbit"],
            "psnr_grid": vars(gcfg),
            "width": width,
            "height": height,
            "camera_distance": meta["camera_distance"],
            "target_radius": meta["target_radius"],
        },
    )
    total_s = time.perf_counter() - t_start
    per_ctx = table.groupby("context").agg(psnr=("psnr", "mean"), reward=("reward", "mean"), eclipse=("eclipse", "first"))
    n = max(timing["n_rendered"], 1)
    _write_json(
        out / "metrics.json",
        {
            "total_s": total_s,
            "render_pred_s": timing["render_pred_s"],
            "render_gt_s": timing["render_gt_s"],
            "n_rendered": timing["n_rendered"],
            "ms_per_pred_render": 1e3 * timing["render_pred_s"] / n,
            "ms_per_gt_render": 1e3 * timing["render_gt_s"] / n,
            "n_contexts": int(per_ctx.shape[0]),
            "n_eclipse_contexts": int(per_ctx["eclipse"].sum()),
            "n_views": gcfg.n_views,
            "width": width,
            "height": height,
            "mean_psnr_db": float(table["psnr"].mean()),  # lit contexts only (eclipse PSNR is NaN)
            "mean_reward": float(table["reward"].mean()),
            "mean_psnr_db_per_context": {int(k): float(v) for k, v in per_ctx["psnr"].items()},
            "mean_reward_per_context": {int(k): float(v) for k, v in per_ctx["reward"].items()},
        },
    )


def load_psnr_grid(path: Path) -> pd.DataFrame:
    """Read a ``psnr_grid.csv`` (a file, or a ``psnr_grid`` stage folder); checks its columns."""
    path = Path(path)
    if path.is_dir():
        path = path / GRID_FILE
    table = pd.read_csv(path)
    missing = [c for c in GRID_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: not a PSNR-grid table, missing column(s) {missing}")
    table["eclipse"] = table["eclipse"].astype(bool)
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
        (fields, infos): ``fields`` maps method → :class:`SHRewardField`: ``sun_mlp`` (the paper's
        model), ``static_sh``, ``nearest_context_sh``, ``linear_context_sh`` (its alternatives), each
        also as ``<name>+gate``; ``infos`` maps ``sun_mlp`` / ``sun_mlp+gate`` to the training record
        of :func:`fit_sh_reward_model`.
    """
    s, v, r = _arrays(train)
    val_arrays = _arrays(val) if val is not None and len(val) else None
    fields: dict[str, SHRewardField] = {}
    infos = {}
    for suffix, gate in (("", None), ("+gate", eclipse_gate)):
        mlp, infos["sun_mlp" + suffix] = fit_sh_reward_model(
            s, v, r, config, seed=seed, val=val_arrays, eclipse_gate=gate
        )
        fields["sun_mlp" + suffix] = mlp
        fields["static_sh" + suffix] = StaticSH.fit(s, v, r, config.degree, eclipse_gate=gate)
        fields["nearest_context_sh" + suffix] = InterpolatedSH.fit(s, v, r, config.degree, "nearest", gate)
        n_fit = len(np.unique(training_samples(s, v, r, gate)[0], axis=0))
        if n_fit >= 2:  # linear interpolation needs two contexts to blend
            fields["linear_context_sh" + suffix] = InterpolatedSH.fit(s, v, r, config.degree, "linear", gate)
    return fields, infos


def score_fields(fields: dict[str, SHRewardField], splits: dict[str, pd.DataFrame]):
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
    if not meta_path.exists():
        raise FileNotFoundError(f"{meta_path} not found: {grid_dir} is not a finished psnr_grid stage folder")
    gate = eclipse_sun_x(float(json.loads(meta_path.read_text())["orbit"]["altitude_m"]))
    ctx = table.groupby("context").first()
    disagree = ctx.index[(ctx["sun_x"].to_numpy() < gate) != ctx["eclipse"].to_numpy()].tolist()
    if disagree:
        raise ValueError(
            f"{grid_dir}: eclipse flags of context(s) {disagree} disagree with the orbit's shadow test s_x < {gate:.4f}"
        )
    return gate


def run_reward_model(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``reward_model``: fit eqs. (5)–(6) to ``inputs["psnr_grid"]``, report, plot.

    Reads ``cfg["reward_model"]`` (:class:`RewardModelConfig`) and ``cfg["seed"]``;
    ``inputs["psnr_grid"]`` holds ``psnr_grid.csv`` and ``grid_meta.json``. Writes
    ``reward_model.npz`` (load with :meth:`SHRewardModel.load`), ``fit_report.json`` and
    ``fit_report.csv`` (MSE and R² per method and split), ``fit_report_per_context.csv``,
    ``metrics.json`` and the polar heatmaps ``reward_polar_heldout.png`` and
    ``reward_polar_all_contexts.png``.
    """
    from splatrl.plots.reward import plot_reward_polar

    t_start = time.perf_counter()
    mcfg = RewardModelConfig.from_dict(cfg.get("reward_model"))
    seed = int(cfg.get("seed", 0))
    table = load_psnr_grid(inputs["psnr_grid"])
    gate = grid_eclipse_gate(inputs["psnr_grid"], table)
    train, val = split_grid(table, mcfg.val_contexts)
    fields, infos = fit_models(train, mcfg, seed, gate, val)
    chosen = "sun_mlp+gate" if mcfg.eclipse_gate else "sun_mlp"
    out = Path(out)
    fields[chosen].save(out / MODEL_FILE)
    summary, per_ctx = score_fields(fields, {"train": train, "val": val})
    summary.to_csv(out / "fit_report.csv", index=False, float_format="%.6g")
    per_ctx.to_csv(out / "fit_report_per_context.csv", index=False, float_format="%.6g")
    scores = {f"{row.method}/{row.split}": {"mse": row.mse, "r2": row.r2, "n": row.n} for row in summary.itertuples()}
    fit_s = {k: info["fit_s"] for k, info in infos.items()}
    _write_json(
        out / "fit_report.json",
        {
            "config": vars(mcfg),
            "seed": seed,
            "saved_model": chosen,
            "eclipse_gate_sun_x": gate,
            "train_contexts": sorted(int(c) for c in train["context"].unique()),
            "val_contexts": mcfg.val_contexts,
            "scores": scores,
            "fit_s": fit_s,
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
    _write_json(
        out / "metrics.json",
        {"fit_s": fit_s, "total_s": time.perf_counter() - t_start, "epochs": mcfg.epochs, "saved_model": chosen,
         "scores": scores},
    )  # fmt: skip
