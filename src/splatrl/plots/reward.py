"""Polar heatmaps of the view-dependent reward per Sun context (measured vs SH models).

Layout as in the paper: the full sphere of view directions in polar coordinates, north pole
(+z) at the centre, south pole on the rim, radius = polar angle θ, angle = azimuth φ from +x.
Measured values exist only at the sampled view directions; they are interpolated onto the plot
grid for display only (the models are fit to the samples themselves).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy.interpolate import RBFInterpolator  # noqa: E402

# Raster of each polar panel [px]: 3° per pixel along a radius, fine enough for degree-4 SH.
PANEL_PX = 121


def polar_raster(n: int = PANEL_PX):
    """Directions of an ``n``×``n`` polar-disk raster: centre = north pole (+z), rim = south pole.

    Pixel (row i, column j) sits at disk coordinates (px, py) in [-1, 1]² (row 0 at py = -1, so
    draw with ``origin="lower"``); radius ρ = |(px, py)| maps to polar angle θ = π ρ and the pixel's
    angle to azimuth φ, so +x is right and +y up. Returns (dirs [n,n,3], inside bool [n,n]).
    """
    c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    px, py = np.meshgrid(c, c)
    rho = np.hypot(px, py)
    theta, phi = np.pi * np.minimum(rho, 1.0), np.arctan2(py, px)
    dirs = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)
    return dirs, rho <= 1.0


def disk_xy(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Disk coordinates (px, py) of unit directions [...,3] in the layout of :func:`polar_raster`."""
    d = np.asarray(d, float)
    rho = np.arccos(np.clip(d[..., 2] / np.linalg.norm(d, axis=-1), -1.0, 1.0)) / np.pi
    phi = np.arctan2(d[..., 1], d[..., 0])
    return rho * np.cos(phi), rho * np.sin(phi)


def interpolate_on_sphere(sample_dirs: np.ndarray, values: np.ndarray, query_dirs: np.ndarray) -> np.ndarray:
    """Interpolate ``values`` [N] at unit ``sample_dirs`` [N,3] to ``query_dirs`` [...,3] (display only).

    A linear-kernel RBF in 3-D chordal distance: exact at the samples, no overshoot-prone
    smoothness assumptions, and no seam at φ = ±π or singularity at the poles.
    """
    rbf = RBFInterpolator(np.asarray(sample_dirs, float), np.asarray(values, float), kernel="linear")
    q = np.asarray(query_dirs, float)
    return rbf(q.reshape(-1, 3)).reshape(q.shape[:-1])


def polar_panel(
    ax, values, inside, title: str, sun_dir, cmap: str, vmin: float = 0.0, vmax: float = 1.0, grid_color: str = "0.75"
):
    """One disk: ``values`` [n,n] on the raster of :func:`polar_raster`, rings at θ = 45°, 90°, 135°.

    Colours span [``vmin``, ``vmax``]; ``sun_dir`` [3] is marked with a star (None: no star);
    ``grid_color``: rings, spokes and ring labels (darker for light colour maps). Returns the
    image, for a colour bar.
    """
    img = np.ma.masked_where(~inside, values)
    im = ax.imshow(img, origin="lower", extent=(-1, 1, -1, 1), vmin=vmin, vmax=vmax, cmap=cmap, interpolation="nearest")
    t = np.linspace(0, 2 * np.pi, 200)
    for k, deg in enumerate((45, 90, 135, 180)):
        rho = deg / 180.0
        ax.plot(rho * np.cos(t), rho * np.sin(t), color=grid_color if deg < 180 else "k", lw=0.4 if deg < 180 else 0.8)
        if deg < 180:
            label_color = "0.85" if grid_color == "0.75" else grid_color
            ax.text(rho * np.cos(0.5), rho * np.sin(0.5), f"{deg}°", fontsize=5, color=label_color)
    for a in np.radians([0, 90, 180, 270]):
        ax.plot([0, np.cos(a)], [0, np.sin(a)], color=grid_color, lw=0.3)
    for label, (x, y) in {"+x": (1.08, 0), "+y": (0, 1.08), "-x": (-1.08, 0), "-y": (0, -1.08)}.items():
        ax.text(x, y, label, fontsize=6, ha="center", va="center")
    if sun_dir is not None:
        sx, sy = disk_xy(np.asarray(sun_dir, float))
        ax.plot([sx], [sy], marker="*", ms=10, mfc="yellow", mec="k", mew=0.7, ls="none")
    ax.set_xlim(-1.18, 1.18)
    ax.set_ylim(-1.18, 1.18)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title, fontsize=7)
    return im


def plot_reward_polar(
    table: pd.DataFrame,
    contexts: Sequence[int],
    predictions: Mapping[str, object],
    path: Path,
    title: str = "",
    max_columns: int = 6,
) -> None:
    """Polar heatmaps: per context, the measured reward above each model's prediction.

    Contexts fill columns left to right; after ``max_columns`` they wrap into a new band of rows
    (measured row, then one row per model).

    Args:
        table: PSNR-grid table (columns of :data:`splatrl.reward.psnr.GRID_COLUMNS`).
        contexts: Sun-context indices to show.
        predictions: row label → object with ``reward(sun_dirs [...,3], view_dirs [...,3])``
            (an :class:`splatrl.reward.model.SHRewardMap`), evaluated on the plot grid.
        path: output PNG.
        title: figure title.
        max_columns: contexts per band, >= 1.
    """
    contexts = list(contexts)
    if not contexts:
        raise ValueError("plot_reward_polar: no contexts to plot")
    if max_columns < 1:
        raise ValueError(f"plot_reward_polar: max_columns must be >= 1, got {max_columns}")
    dirs, inside = polar_raster()
    rows = ["measured"] + list(predictions)
    n_cols = min(len(contexts), max_columns)
    n_bands = -(-len(contexts) // n_cols)
    fig, axes = plt.subplots(
        n_bands * len(rows), n_cols, figsize=(2.1 * n_cols + 1.0, 2.3 * n_bands * len(rows) + 0.8), squeeze=False
    )
    fig.subplots_adjust(left=0.02, right=0.86, bottom=0.02, top=1 - 0.8 / (2.3 * n_bands * len(rows) + 0.8),
                        wspace=0.05, hspace=0.25)  # fmt: skip
    for ax in axes.ravel():
        ax.set_visible(False)  # cells are shown as they are filled; a short last band leaves gaps
    mesh = None
    for k, ctx in enumerate(contexts):
        col, row0 = k % n_cols, (k // n_cols) * len(rows)
        sub = table[table["context"] == ctx].sort_values("view")
        if sub.empty:
            raise ValueError(f"plot_reward_polar: context {ctx} is not in the table")
        sun = sub[["sun_x", "sun_y", "sun_z"]].to_numpy()[0]
        v = sub[["view_x", "view_y", "view_z"]].to_numpy()
        label = f"ctx {ctx}, ν={np.degrees(sub['true_anomaly'].iloc[0]):.0f}°"
        if bool(sub["eclipse"].iloc[0]):
            label += " (eclipse)"
        measured = np.clip(interpolate_on_sphere(v, sub["reward"].to_numpy(), dirs), 0.0, 1.0)
        ax = axes[row0, col]
        ax.set_visible(True)
        mesh = polar_panel(ax, measured, inside, f"measured\n{label}", sun, "magma")
        ax.scatter(*disk_xy(v), s=1.0, c="cyan", alpha=0.35, lw=0)  # where the samples are
        for i, name in enumerate(predictions, start=1):
            ax = axes[row0 + i, col]
            ax.set_visible(True)
            pred = predictions[name].reward(sun, dirs)  # one Sun [3] broadcasts: c(s) evaluated once
            polar_panel(ax, pred, inside, f"{name}\n{label}", sun, "magma")
    cax = fig.add_axes((0.89, 0.25, 0.02, 0.5))
    fig.colorbar(mesh, cax=cax, label="reward")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
