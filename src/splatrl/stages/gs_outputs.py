"""Outputs shared by every stage that trains a GS model (``coarse_gs``, ``refine``): the model,
its 3DGS PLY, the training curve, PSNR on the evaluation views inside and outside the withheld cone,
and the depth figure."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

from splatrl.core.image import psnr_from_mse
from splatrl.core.io import write_timings
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.gs.model import MODEL_FILE
from splatrl.gs.train import evaluate

PLY_FILE = "point_cloud.ply"
CURVE_FILE = "train_curve.csv"
DEPTH_FIGURE = "depth_eval.png"
TIMING_COLUMNS = ("elapsed_s",)
"""Columns of the training curve that measure time: written to timings.json, not train_curve.csv."""


def _mean_or_none(x: np.ndarray):
    return float(np.mean(x)) if x.size else None


def _pooled_or_none(mse: np.ndarray):
    return float(psnr_from_mse(np.mean(mse))) if mse.size else None


def psnr_summary(psnrs: np.ndarray, eval_views) -> dict:
    """PSNR [dB] of the lit evaluation views: all, inside and outside the withheld cone (None where
    a group is empty, e.g. inside the cone when nothing is withheld).

    ``psnr_*`` is the mean of per-view PSNRs (the per-image PSNR of eq. 9, as the reward uses it);
    ``psnr_pooled_*`` is the PSNR of the mean MSE over the group, which all-black views (camera on
    the target's shadowed side, ~70 dB each) cannot inflate.
    """
    lit = ~np.asarray(eval_views.eclipse, dtype=bool)
    cone = np.asarray(eval_views.in_cone, dtype=bool)
    mse = 10.0 ** (-np.asarray(psnrs) / 10.0)
    groups = {"eval_lit": lit, "in_cone": lit & cone, "out_cone": lit & ~cone}
    doc = {f"psnr_{k}": _mean_or_none(psnrs[m]) for k, m in groups.items()}
    doc.update({f"psnr_pooled_{k}": _pooled_or_none(mse[m]) for k, m in groups.items()})
    doc.update({f"n_{k}": int(m.sum()) for k, m in groups.items()})
    return doc


def figure_views(eval_views, per_group: int = 3) -> np.ndarray:
    """Indices of up to ``per_group`` lit evaluation views inside and outside the cone, the ones
    with the most sunlit target pixels (most informative images and depth maps)."""
    lit = ~np.asarray(eval_views.eclipse, dtype=bool)
    fg = (eval_views.images.max(-1) > 0.05).reshape(len(eval_views), -1).sum(1)
    picks = []
    for group in (lit & eval_views.in_cone, lit & ~eval_views.in_cone):
        idx = np.nonzero(group)[0]
        picks.extend(idx[np.argsort(-fg[idx], kind="stable")][:per_group].tolist())
    return np.asarray(picks, dtype=int)


def write_depth_figure(model, eval_views, psnrs: np.ndarray, path: Path, title: str) -> None:
    from splatrl.plots.gs import plot_depth_comparison

    idx = figure_views(eval_views)
    if idx.size == 0:
        raise ValueError("no lit evaluation view to plot")
    rgb, depth, alpha = [], [], []
    with torch.no_grad():
        for i in idx:
            r = model.render(eval_views.viewmats[i], eval_views.Ks[i], eval_views.width, eval_views.height,
                             eval_views.sun_dirs[i])
            rgb.append(r["rgb"].clamp(0, 1).cpu().numpy())
            depth.append(r["depth"][..., 0].cpu().numpy())
            alpha.append(r["alpha"][..., 0].cpu().numpy())
    titles = [f"{'in' if eval_views.in_cone[i] else 'out'} cone, ctx {int(eval_views.context[i])}\n"
              f"PSNR {psnrs[i]:.1f} dB" for i in idx]
    plot_depth_comparison(eval_views.images[idx], np.stack(rgb), eval_views.depths[idx], np.stack(depth),
                          np.stack(alpha), titles, path, suptitle=title)


def write_model_outputs(model, curve, eval_views, out: Path, extra: dict, title: str) -> dict:
    """Write model.pt, point_cloud.ply, train_curve.csv, depth_eval.png and metrics.json (the PSNR
    summary on ``eval_views`` plus ``extra``) into ``out``; returns the metrics.

    The curve's timing columns (:data:`TIMING_COLUMNS`) go to ``timings.json`` as
    ``train_curve_<column>`` lists, so the CSV is the same in every run with the same seed."""
    out = Path(out)
    model.save(out / MODEL_FILE)
    model.save_ply(out / PLY_FILE)
    timed = [c for c in TIMING_COLUMNS if c in curve.columns]
    if timed:
        write_timings(out, {f"train_curve_{c}": curve[c].tolist() for c in timed})
    curve.drop(columns=timed).to_csv(out / CURVE_FILE, index=False)
    psnrs = evaluate(model, eval_views)
    metrics = {**psnr_summary(psnrs, eval_views), "n_gaussians": model.num_gaussians, **extra}
    write_depth_figure(model, eval_views, psnrs, out / DEPTH_FIGURE, title)
    for k, v in metrics.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise FloatingPointError(f"metric {k} is {v}")
    (out / METRICS_FILE).write_text(json.dumps(metrics, indent=2))
    return metrics
