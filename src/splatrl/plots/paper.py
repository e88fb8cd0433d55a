"""The paper's Figures 3–7 equivalents: per-policy inspection figures, illumination of the captured
images, and the change in held-out PSNR per view direction.

* Figs. 3–5 (:func:`plot_policy_figure`): (a) the coverage waypoints on the unit sphere, coloured
  by when they were inspected, with the capture view directions; (b) the chaser's body-frame view
  direction over time drawn over a PSNR map (polar layout of :mod:`splatrl.plots.reward`: north
  pole +z at the centre, radius = polar angle θ, azimuth φ from +x towards +y); (c) the 3-D LVLH
  trajectory with the target at the origin and the inspection sphere.
* Fig. 6 (:func:`plot_illumination`): lit fraction and mean brightness of the target pixels per
  capture, and each series' best-lit capture.
* Fig. 7 (:func:`plot_psnr_change`, :func:`plot_psnr_change_contexts`): ΔPSNR = PSNR_model −
  PSNR_coarse per view direction (mean over lit Sun contexts, or per context), on one symmetric
  diverging colour scale.

Heat maps are interpolated from the sampled view directions for display only; every number in
``figures.json`` comes from the samples themselves (:mod:`splatrl.reward.psnr_change`,
:mod:`splatrl.rl.rollouts`), and the functions here only draw what they are given (the stage
``figures`` computes and loads it). Each figure is saved as PNG and PDF.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.patheffects as pe  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from splatrl.plots.reward import disk_xy, interpolate_on_sphere, polar_panel, polar_raster  # noqa: E402
from splatrl.rl.rollouts import Rollout, vectors  # noqa: E402

PSNR_CMAP = "viridis"
DELTA_CMAP = "RdBu"
TRAJ_COLORS = ("#e8112d", "#ff9f1c")  # first / second trajectory
WAYPOINT_STYLES = (  # class → (label, colour); class k+1 = first inspected by the k-th rollout
    ("not inspected", "0.72"),
    ("inspected initially (coarse views)", "tab:blue"),
    ("newly inspected by trajectory 1", "tab:green"),
    ("newly inspected by trajectory 2", "tab:purple"),
)
DPI = 130


# ------------------------------------------------------------------------------------- drawing


def save(fig, stem: Path) -> list[str]:
    """Write ``fig`` to ``<stem>.png`` and ``<stem>.pdf``, close it; returns the file names."""
    stem = Path(stem)
    names = []
    for ext in ("png", "pdf"):
        # no creation date in the PDF: a rerun (or the same job on another host) gives the same bytes
        fig.savefig(stem.with_suffix(f".{ext}"), dpi=DPI, **({"metadata": {"CreationDate": None}} if ext == "pdf" else {}))
        names.append(stem.with_suffix(f".{ext}").name)
    plt.close(fig)
    return names


def _polar_map(ax, dirs, values, title, cmap, vmin, vmax, sun_dir=None, grid_color="0.75"):
    """Interpolated polar heat map of ``values`` [V] sampled at unit ``dirs`` [V, 3] (display only;
    non-finite samples are left out)."""
    raster, inside = polar_raster()
    ok = np.isfinite(values)
    img = interpolate_on_sphere(np.asarray(dirs)[ok], np.asarray(values)[ok], raster)
    return polar_panel(ax, img, inside, title, sun_dir, cmap, vmin=vmin, vmax=vmax, grid_color=grid_color)


def _polar_path(ax, dirs, color, label, z=3):
    """Draw a path of unit ``dirs`` [T, 3] on the polar disk, broken where it jumps across the rim."""
    px, py = disk_xy(dirs)
    jump = np.hypot(np.diff(px), np.diff(py)) > 0.25  # near the south pole neighbours sit far apart
    px, py = np.insert(px, np.flatnonzero(jump) + 1, np.nan), np.insert(py, np.flatnonzero(jump) + 1, np.nan)
    ax.plot(px, py, color=color, lw=1.3, label=label, zorder=z,
            path_effects=[pe.Stroke(linewidth=2.4, foreground="k"), pe.Normal()])  # fmt: skip


def _capture_marks_polar(ax, rollout, color):
    px, py = disk_xy(vectors(rollout.captures, "view"))
    ax.scatter(px, py, s=16, c=color, edgecolors="white", linewidths=0.6, zorder=5)


def _cone_boundary(ax, axis, half_angle_deg):
    """Dashed boundary of the withheld cone on the polar disk."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    u = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(a, u)
    t = np.linspace(0, 2 * np.pi, 361)
    h = np.radians(half_angle_deg)
    d = np.cos(h) * a + np.sin(h) * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * w)
    px, py = disk_xy(d)
    ax.plot(px, py, color="k", lw=0.9, ls="--", zorder=4)


def _unit_sphere_wire(ax, radius, color="0.6", alpha=0.35, n=13):
    u = np.linspace(0, 2 * np.pi, 2 * n)
    v = np.linspace(0, np.pi, n)
    ax.plot_wireframe(radius * np.outer(np.cos(u), np.sin(v)), radius * np.outer(np.sin(u), np.sin(v)),
                      radius * np.outer(np.ones_like(u), np.cos(v)), color=color, lw=0.4, alpha=alpha)  # fmt: skip


def _waypoint_panel(ax, rollouts, classes):
    """(a): waypoints on the unit sphere by class (far side faded), capture directions outside it."""
    elev, azim = 22.0, 35.0
    ax.view_init(elev=elev, azim=azim)
    eye = np.array([np.cos(np.radians(elev)) * np.cos(np.radians(azim)),
                    np.cos(np.radians(elev)) * np.sin(np.radians(azim)), np.sin(np.radians(elev))])  # fmt: skip
    _unit_sphere_wire(ax, 1.0, alpha=0.2)
    normals = vectors(rollouts[0].waypoints, "")
    front = normals @ eye >= 0
    for k, (label, color) in enumerate(WAYPOINT_STYLES[: len(rollouts) + 2]):
        sel = classes == k
        n_k = int(sel.sum())
        for side, alpha in ((front, 1.0), (~front, 0.25)):
            p = normals[sel & side]
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=16, c=color, alpha=alpha, edgecolors="k", linewidths=0.3,
                       depthshade=False, label=f"{label} ({n_k})" if alpha == 1.0 else None)  # fmt: skip
    for k, r in enumerate(rollouts):
        v = 1.3 * vectors(r.captures, "view")
        tag = f"capture directions, trajectory {k + 1}" if len(rollouts) > 1 else "capture directions"
        ax.scatter(v[:, 0], v[:, 1], v[:, 2], marker="x", s=14, c=TRAJ_COLORS[k], depthshade=False, label=tag)
    for a, lab in enumerate(("x", "y", "z")):
        e = np.zeros(3)
        e[a] = 1.55
        ax.plot(*np.stack([np.zeros(3), e], 1), color="k", lw=0.8)
        ax.text(*(1.12 * e), f"+{lab}", fontsize=7)
    ax.set_box_aspect((1, 1, 1))
    for set_lim in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        set_lim(-1.4, 1.4)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_zticks([])
    ax.set_xlabel("x (radial)", fontsize=7, labelpad=-12)
    ax.set_ylabel("y (along-track)", fontsize=7, labelpad=-12)
    ax.set_zlabel("z (orbit normal)", fontsize=7, labelpad=-12)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02), fontsize=6, ncol=1, frameon=False)


def _lvlh_panel(ax, rollouts, r_inspect_m):
    """(c): LVLH trajectories [m] with the target at the origin and the inspection sphere."""
    ax.view_init(elev=24.0, azim=-55.0)
    _unit_sphere_wire(ax, r_inspect_m, alpha=0.25)
    extent = r_inspect_m
    for k, r in enumerate(rollouts):
        p = vectors(r.trajectory, "")
        c = vectors(r.captures, "")
        extent = max(extent, float(np.abs(p).max()))
        tag = f"trajectory {k + 1}" if len(rollouts) > 1 else "trajectory"
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=TRAJ_COLORS[k], lw=1.0, label=tag)
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=12, c=TRAJ_COLORS[k], edgecolors="k", linewidths=0.4,
                   depthshade=False, label=f"captures ({len(c)})")  # fmt: skip
        ax.scatter(*p[0], marker="^", s=30, c="k", depthshade=False, label="start" if k == 0 else None)
        ax.scatter(*p[-1], marker="s", s=22, c="k", depthshade=False, label="end" if k == len(rollouts) - 1 else None)
    ax.scatter([0], [0], [0], marker="*", s=60, c="gold", edgecolors="k", linewidths=0.5, depthshade=False,
               label="target")  # fmt: skip
    lim = 1.05 * extent
    for set_lim in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        set_lim(-lim, lim)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x radial [m]", fontsize=7, labelpad=-4)
    ax.set_ylabel("y along-track [m]", fontsize=7, labelpad=-4)
    ax.set_zlabel("z orbit normal [m]", fontsize=7, labelpad=-4)
    ax.tick_params(labelsize=5, pad=-2)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02), fontsize=6, ncol=2, frameon=False)


def psnr_limits(values: Sequence[np.ndarray]) -> tuple[float, float]:
    """Colour range [dB] of PSNR maps: 2nd–98th percentile of the pooled values."""
    v = np.concatenate([np.asarray(x, float).ravel() for x in values])
    v = v[np.isfinite(v)]
    lo, hi = (float(x) for x in np.percentile(v, [2, 98]))
    return (lo, hi) if hi > lo else (lo, lo + 1.0)


def plot_policy_figure(
    rollouts: Sequence[Rollout],
    classes: np.ndarray,
    maps: Sequence[tuple[str, np.ndarray, np.ndarray, Sequence[int]]],
    stem: Path,
    title: str,
    r_inspect_m: float,
) -> list[str]:
    """Figs. 3–5: (a) waypoints, (b…) view-direction trajectories over PSNR maps, (last) LVLH 3-D.

    Args:
        rollouts: one or two rollouts with trajectories (two: the second continues the first).
        classes: per waypoint of ``rollouts[0]``, int [W], when it was first inspected
            (:func:`splatrl.rl.rollouts.waypoint_classes`; the index into :data:`WAYPOINT_STYLES`).
        maps: per polar panel (title, dirs [V, 3], mean PSNR [V] in dB, indices of ``rollouts``
            drawn on it); all maps share one colour scale.
        stem: output path without suffix (PNG and PDF are written).
        title: figure title.
        r_inspect_m: inspection-sphere radius [m].
    Returns the file names written.
    """
    n_maps = len(maps)
    fig = plt.figure(figsize=(4.0 * (n_maps + 2), 5.2))
    gs = fig.add_gridspec(1, n_maps + 2, left=0.01, right=0.99, bottom=0.2, top=0.86, wspace=0.12)
    ax_a = fig.add_subplot(gs[0, 0], projection="3d")
    _waypoint_panel(ax_a, rollouts, classes)
    ax_a.set_title("(a) coverage waypoints (unit normals)\nand capture view directions", fontsize=8)
    vmin, vmax = psnr_limits([m[2] for m in maps])
    im, polar_axes = None, []
    for i, (map_title, dirs, psnr, which) in enumerate(maps):
        ax = fig.add_subplot(gs[0, 1 + i])
        polar_axes.append(ax)
        im = _polar_map(ax, dirs, psnr, f"({chr(ord('b') + i)}) view direction over time on\n{map_title}",
                        PSNR_CMAP, vmin, vmax)  # fmt: skip
        for k in which:
            r = rollouts[k]
            tag = f"trajectory {k + 1}" if len(rollouts) > 1 else "view direction"
            _polar_path(ax, vectors(r.trajectory, ""), TRAJ_COLORS[k], tag)
            _capture_marks_polar(ax, r, TRAJ_COLORS[k])
            for row, marker in ((0, "^"), (-1, "s")):
                px, py = disk_xy(vectors(r.trajectory.iloc[[row]], ""))
                ax.plot(px, py, marker=marker, ms=6 if marker == "^" else 5, mfc="k", mec="white", ls="none", zorder=6)
        ax.plot([], [], marker="o", ms=4, mfc="0.5", mec="white", ls="none", label="captures")
        ax.plot([], [], marker="^", ms=5, mfc="k", mec="white", ls="none", label="start")
        ax.plot([], [], marker="s", ms=4, mfc="k", mec="white", ls="none", label="end")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, 0.0), fontsize=6, ncol=5, frameon=False,
                  handletextpad=0.3, columnspacing=1.0)  # fmt: skip
        ax.text(0.5, -0.08, "centre: north pole (+z), rim: south pole; radius = polar angle θ",
                transform=ax.transAxes, fontsize=6, ha="center")  # fmt: skip
    ax_c = fig.add_subplot(gs[0, n_maps + 1], projection="3d")
    _lvlh_panel(ax_c, rollouts, r_inspect_m)
    ax_c.set_title(f"({chr(ord('b') + n_maps)}) LVLH trajectory, {r_inspect_m:.0f} m inspection sphere", fontsize=8)
    x0, x1 = polar_axes[0].get_position().x0, polar_axes[-1].get_position().x1
    cax = fig.add_axes((x0 + 0.15 * (x1 - x0), 0.095, 0.7 * (x1 - x0), 0.018))
    cb = fig.colorbar(im, cax=cax, orientation="horizontal", extend="both")
    cb.ax.tick_params(labelsize=7)
    cb.set_label(
        "coarse-model PSNR, mean over lit Sun contexts [dB]" if n_maps == 1
        else "model PSNR, mean over lit Sun contexts [dB]", fontsize=8,
    )  # fmt: skip
    fig.suptitle(title, fontsize=10)
    return save(fig, stem)


class Series(NamedTuple):
    """One curve of Fig. 6 and its best-lit capture."""

    label: str
    rollout: Rollout
    offset: int
    """Added to the capture indices: places a second iteration's captures after the first's."""
    color: str
    ls: str
    best: int | None
    """Capture row shown (:func:`splatrl.rl.rollouts.best_capture`); None: no captures."""
    image: np.ndarray | None
    """That capture's image [H, W, C] (:meth:`splatrl.rl.rollouts.Rollout.image`)."""


def plot_illumination(series: Sequence[Series], stem: Path) -> list[str]:
    """Fig. 6: lit fraction and mean brightness of the target pixels per capture, best-lit images.

    Args:
        series: per curve its rollout, label, style and best-lit capture (:class:`Series`).
        stem: output path without suffix.
    """
    n = len(series)
    n_img_cols = 2
    n_img_rows = -(-n // n_img_cols)
    fig = plt.figure(figsize=(11.5, max(5.2, 2.5 * n_img_rows)))
    gs = fig.add_gridspec(max(2, n_img_rows) * 1, 2 + n_img_cols, width_ratios=[2.2, 0.15, 1, 1],
                          left=0.08, right=0.98, bottom=0.1, top=0.84, wspace=0.15, hspace=0.5)  # fmt: skip
    n_rows = max(2, n_img_rows)
    half = n_rows // 2
    ax_lit = fig.add_subplot(gs[:half, 0])
    ax_b = fig.add_subplot(gs[half:, 0], sharex=ax_lit)
    for label, r, offset, color, ls, _, _ in series:
        idx = r.captures["index"].to_numpy(int) + offset
        ax_lit.plot(idx, r.captures["lit_fraction"], color=color, ls=ls, marker="o", ms=3, lw=1, label=label)
        ax_b.plot(idx, r.captures["mean_brightness"], color=color, ls=ls, marker="o", ms=3, lw=1, label=label)
    ax_lit.set_ylabel("lit fraction of\ntarget pixels [–]")
    ax_lit.set_title("Illumination of each captured image", fontsize=9)
    ax_b.set_ylabel("mean brightness of\ntarget pixels (RGB, 0–1)")
    ax_b.set_xlabel("capture index (second iteration after the first)")
    for ax in (ax_lit, ax_b):
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    ax_lit.legend(fontsize=7, loc="best")
    for k, (label, r, offset, color, ls, row, image) in enumerate(series):
        ax = fig.add_subplot(gs[k // n_img_cols, 2 + k % n_img_cols])
        if row is None:
            ax.text(0.5, 0.5, "no captures", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(label, fontsize=7, color=color)
        else:
            ax.imshow(image)
            c = r.captures.iloc[row]
            ax.set_title(f"{label}\ncapture {int(c['index']) + offset}, lit {c['lit_fraction']:.2f}, "
                         f"brightness {c['mean_brightness']:.2f}", fontsize=7, color=color)  # fmt: skip
        ax.set_xticks([])
        ax.set_yticks([])
        for s in ax.spines.values():
            s.set_edgecolor(color)
            s.set_linewidth(2)
    fig.text(0.77, 0.95, "best-case (highest lit fraction) capture of each series", ha="center", fontsize=9)
    return save(fig, stem)


def delta_limit(values: Sequence[np.ndarray]) -> float:
    """Symmetric ΔPSNR colour limit [dB]: 98th percentile of |Δ| pooled, at least 0.1 dB."""
    v = np.abs(np.concatenate([np.asarray(x, float).ravel() for x in values]))
    v = v[np.isfinite(v)]
    return max(float(np.percentile(v, 98)) if len(v) else 0.0, 0.1)


def plot_psnr_change(
    deltas: dict[str, tuple[np.ndarray, np.ndarray]],
    stem: Path,
    vlim: float,
    cone: tuple[Sequence[float], float] | None = None,
    title: str = "",
) -> list[str]:
    """Fig. 7: polar maps of mean ΔPSNR [dB] per view direction, one panel per model.

    Args:
        deltas: panel title → (dirs [V, 3], mean over lit Sun contexts of PSNR_model − PSNR_coarse [V]).
        stem: output path without suffix.
        vlim: colour scale [−vlim, vlim] dB, shared by all panels.
        cone: (axis [3], half angle [deg]) of the withheld cone, drawn dashed; None: not drawn.
    """
    n = len(deltas)
    fig, axes = plt.subplots(1, n, figsize=(3.1 * n + 1.0, 3.9), squeeze=False)
    fig.subplots_adjust(left=0.01, right=0.88, bottom=0.1, top=0.78, wspace=0.06)
    im = None
    for ax, (name, (dirs, d)) in zip(axes[0], deltas.items()):
        im = _polar_map(ax, dirs, d, f"{name}\nmean ΔPSNR {np.mean(d):+.2f} dB", DELTA_CMAP, -vlim, vlim,
                        grid_color="0.45")  # fmt: skip
        if cone is not None:
            _cone_boundary(ax, *cone)
    cax = fig.add_axes((0.9, 0.18, 0.018, 0.55))
    fig.colorbar(im, cax=cax, extend="both", label="ΔPSNR vs coarse model [dB]")
    note = "north pole (+z) at the centre, south pole on the rim; eclipse contexts excluded"
    if cone is not None:
        note += f"; dashed: withheld-cone boundary ({cone[1]:.0f}° from the cone axis)"
    fig.text(0.45, 0.03, note, ha="center", fontsize=7)
    fig.suptitle(title or "Change in held-out PSNR per view direction vs the coarse model "
                 "(mean over lit Sun contexts)", fontsize=10)  # fmt: skip
    return save(fig, stem)


def plot_psnr_change_contexts(
    deltas: dict[str, pd.DataFrame],
    contexts: Sequence[int],
    stem: Path,
    vlim: float,
    cone: tuple[Sequence[float], float] | None = None,
) -> list[str]:
    """Fig. 7 per Sun context: rows = ``contexts``, columns = models, ΔPSNR [dB] maps, Sun marked.

    ``deltas`` maps the column title to a :func:`splatrl.reward.psnr_change.delta_psnr` table.
    """
    names = list(deltas)
    fig, axes = plt.subplots(len(contexts), len(names), figsize=(2.5 * len(names) + 1.0, 2.6 * len(contexts) + 0.7),
                             squeeze=False)  # fmt: skip
    fig.subplots_adjust(left=0.01, right=0.86, bottom=0.04, top=1 - 1.0 / (2.6 * len(contexts) + 0.7),
                        wspace=0.05, hspace=0.25)  # fmt: skip
    im = None
    for i, ctx in enumerate(contexts):
        for j, name in enumerate(names):
            sub = deltas[name][deltas[name]["context"] == ctx].sort_values("view")
            if sub.empty:
                raise ValueError(f"Sun context {ctx} is not a lit context of the {name} grid")
            sun = vectors(sub.iloc[[0]], "sun")[0]
            im = _polar_map(axes[i, j], vectors(sub, "view"), sub["dpsnr"].to_numpy(float),
                            f"{name}, Sun context {ctx}\nmean {sub['dpsnr'].mean():+.2f} dB", DELTA_CMAP, -vlim, vlim,
                            sun_dir=sun, grid_color="0.45")  # fmt: skip
            if cone is not None:
                _cone_boundary(axes[i, j], *cone)
    cax = fig.add_axes((0.89, 0.3, 0.02, 0.4))
    fig.colorbar(im, cax=cax, extend="both", label="ΔPSNR vs coarse model [dB]")
    fig.suptitle("ΔPSNR per view direction for single Sun contexts (star: Sun direction; north pole at the centre)",
                 fontsize=10)  # fmt: skip
    return save(fig, stem)


def pick_contexts(lit_contexts: Sequence[int], n: int = 4) -> list[int]:
    """``n`` lit Sun contexts evenly spread over the sorted ``lit_contexts`` (all if fewer)."""
    lit = sorted(int(c) for c in lit_contexts)
    if len(lit) <= n:
        return lit
    return [lit[i] for i in np.linspace(0, len(lit) - 1, n).round().astype(int)]
