"""PSNR grid: the reconstruction error of a GS model over Sun contexts × view directions (eqs. 9–10).

For each Sun context and each full-sphere view direction the GS model and the ground truth are
rendered with the same camera; PSNR (eq. 9) of the pair is mapped to a reward in [0, 1] (eq. 10).
Eclipse contexts are not rendered: their reward is 0 by the paper's rule and their PSNR is NaN.

Error measures (``measure``): ``"image"`` is the paper's PSNR over the whole image (eq. 9), in
which the black background and dark, unlit views weigh heavily; ``"target"`` is the PSNR over the
pixels that show the target in the ground truth or any light in the prediction (so background
floaters still count), a measure not dominated by how much of the frame is empty.
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from splatrl.core.image import psnr, psnr_from_mse

GRID_FILE = "psnr_grid.csv"  # the table in a psnr_grid stage folder
GRID_META_FILE = "grid_meta.json"  # the dataset orbit and grid settings beside it

# Columns of the grid table, in order (directions are body-frame unit vectors).
GRID_COLUMNS = [
    "context", "true_anomaly", "eclipse", "sun_x", "sun_y", "sun_z",
    "view", "view_x", "view_y", "view_z", "mse", "psnr", "reward",
]  # fmt: skip

RenderFn = Callable[..., object]
"""``render(viewmat [4,4], K [3,3], width, height, sun_dir [3]) -> rgb [H,W,3] in [0,1]`` (the
ground-truth renderer may return a dict with ``rgb`` and a bool ``mask`` [H,W] of target pixels)."""

MEASURES = ("image", "target")
"""Error measures of the grid (see the module docstring)."""
PRED_LIGHT_MIN = 1.0 / 255.0
"""A predicted pixel brighter than this (any channel) enters the ``target`` measure."""


def masked_mse(pred: np.ndarray, gt: np.ndarray, gt_mask: np.ndarray) -> float:
    """MSE of the ``target`` measure: over pixels of ``gt_mask`` [H,W] or with predicted light;
    ``pred``, ``gt`` [H,W,3]. NaN when no pixel qualifies."""
    sel = np.asarray(gt_mask, dtype=bool) | (pred.max(axis=-1) > PRED_LIGHT_MIN)
    return float(np.mean((pred[sel] - gt[sel]) ** 2)) if sel.any() else float("nan")


def psnr_reward(p, low_db: float, high_db: float):
    """Reward of eq. (10): clip((high - p) / (high - low), 0, 1); 1 at or below ``low_db``, 0 at or above ``high_db``.

    ``p`` is a PSNR [dB], scalar or array; NaN stays NaN. Returns float or array like ``p``.
    """
    if not high_db > low_db:
        raise ValueError(f"psnr_reward: high_db ({high_db}) must exceed low_db ({low_db})")
    r = np.clip((high_db - np.asarray(p, dtype=np.float64)) / (high_db - low_db), 0.0, 1.0)
    return float(r) if r.ndim == 0 else r


def _rgb_numpy(img) -> np.ndarray:
    """Render output (numpy or torch, possibly on a GPU or requiring grad) as float64 numpy."""
    if hasattr(img, "detach"):
        img = img.detach().cpu().numpy()
    return np.asarray(img, dtype=np.float64)


def compute_psnr_grid(
    render_pred: RenderFn | None,
    render_gt: RenderFn | None,
    camera: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    sun_contexts: Sequence[dict],
    view_dirs: np.ndarray,
    width: int,
    height: int,
    psnr_low_db: float,
    psnr_high_db: float,
    *,
    measure: str,
    progress: bool = False,
    on_gt: Callable[[dict, int, dict | None], None] | None = None,
    render_pred_suns: Callable[..., object] | None = None,
    ground_truth: Callable[[dict, int], object] | None = None,
) -> tuple[pd.DataFrame, dict]:
    """Render prediction and ground truth per (Sun context, view direction) and score them.

    Args:
        render_pred: GS model renderer ``(viewmat, K, width, height, sun_dir) -> rgb [H,W,3]``
            (None when ``render_pred_suns`` is given).
        render_gt: ground-truth renderer with the same signature (None when ``ground_truth`` is given).
        camera: ``view_dir [3] -> (viewmat [4,4], K [3,3])`` (e.g. :func:`splatrl.render.camera.look_at`
            with the dataset's distance and radius bound in).
        sun_contexts: dicts with ``index`` (int), ``true_anomaly`` [rad], ``sun_dir`` [3] (body
            frame) and ``eclipse`` (bool), as in the dataset's ``meta.json``.
        view_dirs: [V,3] unit view directions (target → camera, body frame).
        width, height: image size [px].
        psnr_low_db, psnr_high_db: bounds of eq. (10) (``psnr_grid.psnr_low_db``, ``psnr_high_db``).
        measure: ``"image"`` (eq. 9 over the whole image) or ``"target"`` (target pixels only;
            the ground truth must then be a dict with ``rgb`` and ``mask``) (``psnr_grid.measure``).
        progress: show a tqdm progress bar over the rendered (context, view) pairs.
        on_gt: called as ``on_gt(ctx, view_index, gt_out)`` after each ground-truth render (the
            renderer's whole output), and with ``gt_out=None`` for each eclipse pair (not rendered):
            other grids on the same lattice reuse the render (:class:`splatrl.reward.geo.GeoGrid`).
        render_pred_suns: instead of ``render_pred``, one call per view for all its lit contexts:
            ``(viewmat, K, width, height, sun_dirs [S,3]) -> rgb [S,H,W,3]``
            (:meth:`splatrl.gs.infer.Renderer.render_suns`: one projection and one compositing for them all).
        ground_truth: instead of ``render_gt``, the stored ground truth: ``(ctx, view_index) ->`` its
            render (:meth:`splatrl.reward.lattice.LatticeGT.render`).

    The views are rendered one after the other, each under every lit context; the table is in
    context order, then view order, whatever the renderers.

    Returns:
        (table, timing): ``table`` has one row per (context, view) with :data:`GRID_COLUMNS`;
        eclipse rows have NaN mse/psnr and reward 0. ``timing`` holds seconds spent in
        the prediction and ground-truth renders (``render_pred_s``, ``render_gt_s``) and the number
        of rendered pairs.
    """
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {MEASURES}, got {measure!r}")
    if (render_pred is None) == (render_pred_suns is None) or (render_gt is None) == (ground_truth is None):
        raise ValueError("compute_psnr_grid needs one prediction (render_pred or render_pred_suns) and one "
                         "ground truth (render_gt or ground_truth)")  # fmt: skip
    view_dirs = np.asarray(view_dirs, dtype=np.float64)
    if view_dirs.ndim != 2 or view_dirs.shape[1] != 3 or len(view_dirs) == 0:
        raise ValueError(f"view_dirs must have shape [V,3] with V >= 1, got {view_dirs.shape}")
    if not sun_contexts:
        raise ValueError("sun_contexts is empty")
    from tqdm.auto import tqdm

    for ctx in sun_contexts:  # all checked before the first (slow) render
        missing = {"index", "true_anomaly", "sun_dir", "eclipse"} - set(ctx)
        if missing:
            raise ValueError(f"sun context {ctx!r} lacks key(s) {sorted(missing)}")
        if np.shape(ctx["sun_dir"]) != (3,):
            raise ValueError(f"sun context {ctx['index']}: sun_dir must have 3 components, got {ctx['sun_dir']!r}")
    if render_pred_suns is None:
        def render_pred_suns(viewmat, K, w, h, suns):
            return [render_pred(viewmat, K, w, h, s) for s in suns]
    if ground_truth is None:
        def ground_truth(ctx, vi):
            viewmat, K = cams[vi]
            return render_gt(viewmat, K, width, height, np.asarray(ctx["sun_dir"], dtype=np.float64))
    cams = [camera(v) for v in view_dirs]  # the same cameras for every context
    lit = [ci for ci, c in enumerate(sun_contexts) if not bool(c["eclipse"])]
    suns = np.array([np.asarray(sun_contexts[ci]["sun_dir"], dtype=np.float64) for ci in lit]).reshape(-1, 3)
    bar = tqdm(total=len(lit) * len(view_dirs), desc="psnr_grid", disable=not progress, mininterval=1.0)
    rows: dict[tuple[int, int], tuple] = {}
    t_pred = t_gt = 0.0
    n_rendered = 0
    for vi, (v, (viewmat, K)) in enumerate(zip(view_dirs, cams)):
        preds = []
        if lit:
            t0 = time.perf_counter()
            preds = [_rgb_numpy(p) for p in render_pred_suns(viewmat, K, width, height, suns)]
            t_pred += time.perf_counter() - t0
            if len(preds) != len(lit):
                raise ValueError(f"render_pred_suns returned {len(preds)} images for {len(lit)} Sun directions")
        pred_of = dict(zip(lit, preds))
        for ci, ctx in enumerate(sun_contexts):
            sun = np.asarray(ctx["sun_dir"], dtype=np.float64)
            eclipse = bool(ctx["eclipse"])
            mse = p = np.nan
            reward = 0.0  # the paper's rule: no reward in eclipse
            if eclipse and on_gt is not None:
                on_gt(ctx, vi, None)
            if not eclipse:
                pred = pred_of[ci]
                t1 = time.perf_counter()
                gt_out = ground_truth(ctx, vi)
                t2 = time.perf_counter()
                if on_gt is not None:
                    on_gt(ctx, vi, gt_out)
                gt_mask = None
                if isinstance(gt_out, dict):
                    gt_mask, gt_out = gt_out.get("mask"), gt_out["rgb"]
                if measure == "target" and gt_mask is None:
                    raise ValueError("measure 'target' needs render_gt to return a dict with 'rgb' and 'mask'")
                gt = _rgb_numpy(gt_out)
                t_gt += t2 - t1
                n_rendered += 1
                bar.update()
                if pred.shape != (height, width, 3) or gt.shape != (height, width, 3):
                    raise ValueError(
                        f"renderers must return [H,W,3] = {(height, width, 3)}, got pred {pred.shape}, gt {gt.shape}"
                    )
                if measure == "image":
                    mse = float(np.mean((pred - gt) ** 2))
                    p = psnr(pred, gt)
                else:
                    mse = masked_mse(pred, gt, gt_mask)
                    if not np.isfinite(mse):
                        raise ValueError(f"measure 'target': context {ctx['index']}, view {vi} shows no target "
                                         "pixel and no predicted light (camera framing?)")
                    p = float(psnr_from_mse(mse))
                reward = psnr_reward(p, psnr_low_db, psnr_high_db)
            rows[(ci, vi)] = (int(ctx["index"]), float(ctx["true_anomaly"]), eclipse, *sun, vi, *v, mse, p, reward)
    bar.close()
    table = pd.DataFrame([rows[k] for k in sorted(rows)], columns=GRID_COLUMNS)
    return table, {"render_pred_s": t_pred, "render_gt_s": t_gt, "n_rendered": n_rendered}
