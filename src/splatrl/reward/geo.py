"""Geometric error grid: where a GS model's geometry is wrong *and* an image could show it, over the
PSNR grid's lattice of Sun contexts × view directions (the geometry-aware reward of ``splatrl-geo``).

For a view direction v (the PSNR grid's camera) and a lit Sun context s:

* T(v): the pixels where the ground truth sees the target;
* W(v): the pixels of T where the GS model is wrong: its accumulated opacity is below
  ``alpha_threshold`` (the mesh's: nothing would be fused there) or its median depth is more than
  ``depth_tol`` × D from the ground truth's depth (D: the target's characteristic span);
* L(v, s): the pixels of T in direct sunlight under s (shadow rays of the ray tracer): an unlit
  pixel cannot supervise geometry photometrically, so it cannot correct it.

The geometric error is e(s, v) = |L ∩ W| / |T| ∈ [0, 1], the share of the visible target that is
lit and wrong, and the reward maps it to [0, 1] as eq. (10) maps PSNR:
r = clip((e − error_low) / (error_high − error_low), 0, 1). Eclipse contexts get reward 0 and a
NaN error, as in the PSNR grid. W depends on the view only (geometry does not depend on the Sun),
so the GS depth is rendered once per view; T, L and the ground-truth depth come from the ground-truth
render the PSNR grid makes anyway.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

GEO_GRID_FILE = "geo_grid.csv"
"""The geometric grid in a ``psnr_grid`` stage folder, beside ``psnr_grid.csv``."""
GEO_COLUMNS = [
    "context", "true_anomaly", "eclipse", "sun_x", "sun_y", "sun_z", "view", "view_x", "view_y", "view_z",
    "target_px", "lit_px", "wrong_px", "lit_wrong_px", "error", "reward",
]  # fmt: skip
"""Columns of ``geo_grid.csv`` (the reward model reads the same lattice and ``reward`` columns as
from a PSNR grid)."""


def wrong_pixels(gs_depth: np.ndarray, gs_alpha: np.ndarray, gt_depth: np.ndarray, gt_mask: np.ndarray,
                 depth_tol_m: float, alpha_threshold: float) -> np.ndarray:  # fmt: skip
    """W: bool [H,W], target pixels (``gt_mask``) where the GS opacity is below ``alpha_threshold``
    or its depth is off the ground truth's by more than ``depth_tol_m`` metres."""
    gs_depth, gs_alpha, gt_depth = (np.asarray(a, dtype=np.float64) for a in (gs_depth, gs_alpha, gt_depth))
    mask = np.asarray(gt_mask, dtype=bool)
    if not (gs_depth.shape == gs_alpha.shape == gt_depth.shape == mask.shape):
        raise ValueError(f"depth maps must share one shape, got {gs_depth.shape}, {gs_alpha.shape}, "
                         f"{gt_depth.shape}, {mask.shape}")  # fmt: skip
    missing = gs_alpha < alpha_threshold
    off = np.abs(gs_depth - gt_depth) > depth_tol_m
    return mask & (missing | off)


def geo_reward(error, low: float, high: float):
    """Reward in [0, 1] of geometric errors ``error`` (eq. 10's shape: 0 at or below ``low``, 1 at
    or above ``high``, linear between; ``geo_grid.error_low`` and ``error_high``)."""
    if not high > low:
        raise ValueError(f"geo reward bounds need error_high > error_low, got {low} and {high}")
    return np.clip((np.asarray(error, dtype=np.float64) - low) / (high - low), 0.0, 1.0)


class GeoGrid:
    """Builds the geometric grid row by row alongside the PSNR grid's ground-truth renders.

    ``wrong``: W per view index ([V] bool [H,W] arrays, from :func:`wrong_pixels`). Call
    :meth:`add` with each lit (context, view) ground-truth render (a dict with ``mask`` and ``lit``)
    and :meth:`add_eclipse` for each eclipse pair, in any order; :meth:`table` returns the grid
    sorted as the PSNR grid (context, then view)."""

    def __init__(self, wrong: list[np.ndarray], view_dirs: np.ndarray, low: float, high: float):
        self.wrong, self.view_dirs = wrong, np.asarray(view_dirs, dtype=np.float64)
        self.low, self.high = float(low), float(high)
        geo_reward(0.0, self.low, self.high)  # checks the bounds before any render
        self.rows: list[tuple] = []

    def _head(self, ctx: dict, vi: int) -> tuple:
        return (int(ctx["index"]), float(ctx["true_anomaly"]), bool(ctx["eclipse"]),
                *np.asarray(ctx["sun_dir"], dtype=np.float64), int(vi), *self.view_dirs[vi])  # fmt: skip

    def add(self, ctx: dict, vi: int, gt_out: dict) -> None:
        mask, lit = np.asarray(gt_out["mask"], bool), np.asarray(gt_out["lit"], bool) & np.asarray(gt_out["mask"], bool)
        w = self.wrong[vi]
        n_t = int(mask.sum())
        if n_t == 0:
            raise ValueError(f"geo grid: context {ctx['index']}, view {vi} shows no target pixel (camera framing?)")
        lw = int((lit & w).sum())
        e = lw / n_t
        self.rows.append((*self._head(ctx, vi), n_t, int(lit.sum()), int(w.sum()), lw, e,
                          float(geo_reward(e, self.low, self.high))))  # fmt: skip

    def add_eclipse(self, ctx: dict, vi: int) -> None:
        self.rows.append((*self._head(ctx, vi), 0, 0, int(self.wrong[vi].sum()), 0, np.nan, 0.0))

    def table(self) -> pd.DataFrame:
        return pd.DataFrame(self.rows, columns=GEO_COLUMNS).sort_values(["context", "view"], kind="stable",
                                                                        ignore_index=True)  # fmt: skip
