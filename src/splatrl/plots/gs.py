"""Depth-map figures of Gaussian-splatting models: ground truth vs GS, side by side (cf. Fig. 8)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_depth_comparison(gt_rgb, gs_rgb, gt_depth, gs_depth, gs_alpha, titles, path: Path,
                          suptitle: str | None = None) -> None:
    """One row per view: GT image, GS image, GT depth, GS depth (shared colour scale per row).

    Args:
        gt_rgb, gs_rgb: [V,H,W,3] in [0,1].
        gt_depth: [V,H,W] camera-z depth [m], 0 = background.
        gs_depth: [V,H,W] expected depth [m]; gs_alpha [V,H,W] its accumulated opacity (pixels
            with alpha < 0.5 are drawn as background).
        titles: V row labels.
        path: PNG to write.
    """
    gt_rgb, gs_rgb = np.asarray(gt_rgb), np.asarray(gs_rgb)
    gt_depth, gs_depth, gs_alpha = np.asarray(gt_depth), np.asarray(gs_depth), np.asarray(gs_alpha)
    V = gt_rgb.shape[0]
    if not (gs_rgb.shape[0] == gt_depth.shape[0] == gs_depth.shape[0] == gs_alpha.shape[0] == len(titles) == V):
        raise ValueError(f"plot_depth_comparison: inconsistent view counts {gt_rgb.shape[0]}, {gs_rgb.shape[0]}, "
                         f"{gt_depth.shape[0]}, {gs_depth.shape[0]}, {gs_alpha.shape[0]}, {len(titles)}")
    if V == 0:
        raise ValueError("plot_depth_comparison: no views to plot")
    fig, axes = plt.subplots(V, 4, figsize=(8.4, 2.2 * V + 0.5), squeeze=False)
    cmap = plt.get_cmap("viridis").with_extremes(bad="black")
    for r in range(V):
        gt = np.where(gt_depth[r] > 0, gt_depth[r], np.nan)
        gs = np.where(gs_alpha[r] >= 0.5, gs_depth[r], np.nan)
        both = np.concatenate([gt[np.isfinite(gt)], gs[np.isfinite(gs)]])
        lo, hi = (np.percentile(both, 1), np.percentile(both, 99)) if both.size else (0.0, 1.0)
        panels = [(np.clip(gt_rgb[r], 0, 1), "GT image"), (np.clip(gs_rgb[r], 0, 1), "GS image"),
                  (gt, "GT depth"), (gs, "GS depth")]
        for c, (img, name) in enumerate(panels):
            ax = axes[r, c]
            if c < 2:
                ax.imshow(img, interpolation="nearest")
            else:
                im = ax.imshow(np.ma.masked_invalid(img), cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(name, fontsize=9)
        axes[r, 0].set_ylabel(titles[r], fontsize=8)
        cb = fig.colorbar(im, ax=axes[r, 3], fraction=0.046, pad=0.03)
        cb.set_label("depth [m]", fontsize=7)
        cb.ax.tick_params(labelsize=6)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    fig.tight_layout()
    fig.savefig(Path(path), dpi=110)
    plt.close(fig)
