"""Figures of the geometric evaluation: fused depth maps, TSDF meshes coloured by their distance
to the ground truth, and Fig. 8 (depth maps of every model around the withheld panel)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path: Path) -> None:
    """Write ``path`` (PNG) and the same figure as PDF beside it, then close the figure."""
    path = Path(path)
    fig.savefig(path, dpi=120)
    fig.savefig(path.with_suffix(".pdf"), metadata={"CreationDate": None})  # no timestamp: reruns give the same bytes
    plt.close(fig)


def _depth_range(maps) -> tuple[float, float]:
    vals = np.concatenate([m[np.isfinite(m) & (m > 0)] for m in maps])
    if vals.size == 0:
        return 0.0, 1.0
    lo, hi = np.percentile(vals, 1), np.percentile(vals, 99)
    return float(lo), float(max(hi, lo + 1e-3))


def plot_depth_sheet(depths, titles, path: Path, suptitle: str | None = None, cols: int = 6) -> None:
    """Contact sheet of fused depth maps.

    Args:
        depths: [V,H,W] camera-z depth [m], 0 = left out (drawn black).
        titles: V panel titles.
        path: PNG to write (a PDF is written beside it).
    """
    depths = np.asarray(depths)
    if depths.ndim != 3 or len(depths) == 0 or len(titles) != len(depths):
        raise ValueError(f"plot_depth_sheet needs [V,H,W] depths with V titles, got {depths.shape}, {len(titles)}")
    V = len(depths)
    cols = min(cols, V)
    rows = int(np.ceil(V / cols))
    lo, hi = _depth_range(list(depths))
    cmap = plt.get_cmap("viridis").with_extremes(bad="black")
    fig, axes = plt.subplots(rows, cols, figsize=(1.6 * cols + 0.8, 1.6 * rows + 0.5), squeeze=False,
                             layout="constrained")  # fmt: skip
    im = None
    for k, ax in enumerate(axes.flat):
        ax.set_xticks([])
        ax.set_yticks([])
        if k >= V:
            ax.axis("off")
            continue
        im = ax.imshow(np.ma.masked_less_equal(depths[k], 0), cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest")
        ax.set_title(titles[k], fontsize=7)
    cb = fig.colorbar(im, ax=axes, fraction=0.025, pad=0.02)
    cb.set_label("camera-z depth [m]", fontsize=8)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    _save(fig, path)


def plot_mesh_distance(images: list[dict], titles: list[str], path: Path, vmax: float, span: float,
                       suptitle: str | None = None) -> None:  # fmt: skip
    """A TSDF mesh seen from several views, each visible point coloured by its distance to the
    ground-truth surface (÷ D), darkened by headlight shading.

    Args:
        images: per view, :func:`splatrl.recon.shade.mesh_distance_image` output (mask, shade,
            distance [m]).
        titles: one per view.
        vmax: top of the colour scale in units of D (distances above it saturate).
        span: the characteristic span D [m].
        path: PNG to write (a PDF is written beside it).
    """
    if not images or len(images) != len(titles):
        raise ValueError(f"plot_mesh_distance needs one title per image, got {len(images)} images, "
                         f"{len(titles)} titles")  # fmt: skip
    if not (vmax > 0 and span > 0):
        raise ValueError(f"vmax and span must be positive, got vmax={vmax}, span={span}")
    cmap = plt.get_cmap("magma_r")
    fig, axes = plt.subplots(1, len(images), figsize=(2.6 * len(images) + 0.9, 3.0), squeeze=False,
                             layout="constrained")  # fmt: skip
    for ax, img, title in zip(axes[0], images, titles):
        d = np.nan_to_num(img["distance"] / span, nan=0.0)
        rgb = cmap(np.clip(d / vmax, 0, 1))[..., :3] * (0.3 + 0.7 * img["shade"][..., None])
        rgb[~img["mask"]] = 0.0
        ax.imshow(np.clip(rgb, 0, 1), interpolation="nearest")
        ax.set_title(title, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, vmax))
    cb = fig.colorbar(sm, ax=axes, fraction=0.03, pad=0.02)
    cb.set_label("distance to ground truth / D", fontsize=8)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    _save(fig, path)


def plot_fig8(rows: dict[str, np.ndarray], col_titles: list[str], path: Path, suptitle: str | None = None) -> None:
    """Fig. 8: depth maps of several models (rows) at the same views (columns), one colour scale
    per column; pixels left out (0) are black.

    Args:
        rows: model name -> [V,H,W] camera-z depth [m], 0 = background (ground truth last, by convention).
        col_titles: V column titles.
        path: PNG to write (a PDF is written beside it).
    """
    names = list(rows)
    if not names:
        raise ValueError("plot_fig8 needs at least one row")
    V = len(col_titles)
    for n in names:
        if np.asarray(rows[n]).ndim != 3 or len(rows[n]) != V:
            raise ValueError(f"plot_fig8: row {n!r} has shape {np.shape(rows[n])}, expected {V} depth maps")
    cmap = plt.get_cmap("viridis").with_extremes(bad="black")
    fig, axes = plt.subplots(len(names), V, figsize=(2.1 * V + 1.3, 2.0 * len(names) + 0.5), squeeze=False,
                             layout="constrained")  # fmt: skip
    for c in range(V):
        lo, hi = _depth_range([np.asarray(rows[n][c]) for n in names])
        for r, n in enumerate(names):
            ax = axes[r, c]
            im = ax.imshow(np.ma.masked_less_equal(rows[n][c], 0), cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(col_titles[c], fontsize=8)
            if c == 0:
                ax.set_ylabel(n, fontsize=8)
        cb = fig.colorbar(im, ax=axes[:, c], fraction=0.05, pad=0.02, location="bottom")
        cb.set_label("depth [m]", fontsize=7)
        cb.ax.tick_params(labelsize=6)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    _save(fig, path)


def plot_point_cloud(mesh, points: np.ndarray, dist_D: np.ndarray, path: Path, title: str = "",
                     n_surface: int = 8000) -> None:
    """A point cloud (``points`` [M,3] m, coloured by ``dist_D``, its distance to ``mesh`` ÷ D) over
    the ground-truth mesh (``n_surface`` points sampled on it, grey), in three orthographic
    projections of the body frame: seen from +x (y–z), from +y (x–z) and from +z (x–y); the wing
    axis is z. Seeded sampling."""
    import trimesh

    surf, _ = trimesh.sample.sample_surface(mesh, n_surface, seed=0)
    lim = 1.05 * float(np.abs(surf).max())
    fig, axes = plt.subplots(1, 3, figsize=(14.0, 5.0), constrained_layout=True)
    sc = None
    for ax, (name, i, j) in zip(axes, (("seen from +x", 1, 2), ("seen from +y", 0, 2), ("seen from +z", 0, 1))):
        ax.scatter(surf[:, i], surf[:, j], s=0.5, c="0.8", rasterized=True)
        if len(points):
            order = np.argsort(-np.asarray(dist_D))  # nearest drawn last, on top
            sc = ax.scatter(points[order, i], points[order, j], s=12, c=np.asarray(dist_D)[order], cmap="plasma",
                            vmin=0.0, vmax=0.05, edgecolors="k", linewidths=0.25)  # fmt: skip
        ax.set(xlim=(-lim, lim), ylim=(-lim, lim), aspect="equal", title=name,
               xlabel="xyz"[i] + " [m]", ylabel="xyz"[j] + " [m]")  # fmt: skip
    if sc is not None:
        fig.colorbar(sc, ax=axes, shrink=0.8, label="distance to the true surface ÷ D", extend="max")
    fig.suptitle(title or f"{len(points)} points over the ground-truth mesh", fontsize=11)
    _save(fig, path)
