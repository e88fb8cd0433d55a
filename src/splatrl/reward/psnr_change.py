"""The change in held-out PSNR per view direction between two models' PSNR grids on one lattice
(the numbers behind Fig. 7): ΔPSNR = PSNR_model − PSNR_coarse per lit (Sun context, view), its
mean per view over the lit contexts, and those means inside and outside the withheld cone."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd

VIEW_COLUMNS = ["view_x", "view_y", "view_z"]


def mean_psnr_per_view(grid: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Per view direction, the mean PSNR [dB] over the lit Sun contexts of a PSNR-grid table.

    Returns (dirs [V, 3] unit body frame, psnr [V]) sorted by view index.
    """
    lit = grid[~grid["eclipse"].astype(bool)]
    if lit.empty:
        raise ValueError("PSNR grid has no lit Sun context")
    g = lit.groupby("view", sort=True)
    return g[VIEW_COLUMNS].first().to_numpy(float), g["psnr"].mean().to_numpy(float)


def delta_psnr(model: pd.DataFrame, coarse: pd.DataFrame, name: str = "model") -> pd.DataFrame:
    """PSNR_model − PSNR_coarse [dB] per lit (context, view) of two grids on the same lattice.

    Returns columns context, view, view_x, view_y, view_z, sun_x, sun_y, sun_z, dpsnr. Raises if
    the grids differ in their (context, view) pairs, view directions or eclipse flags.
    """
    keys = ["context", "view"]
    m = model.merge(coarse, on=keys, how="outer", suffixes=("", "_coarse"), indicator=True)
    if (m["_merge"] != "both").any() or len(m) != len(model):
        raise ValueError(f"PSNR grids of {name} and the coarse model cover different (context, view) pairs")
    if np.abs(m[VIEW_COLUMNS].to_numpy(float) - m[[f"{c}_coarse" for c in VIEW_COLUMNS]].to_numpy(float)).max() > 1e-6:
        raise ValueError(f"PSNR grids of {name} and the coarse model use different view lattices")
    if (m["eclipse"].astype(bool) != m["eclipse_coarse"].astype(bool)).any():
        raise ValueError(f"PSNR grids of {name} and the coarse model disagree on eclipse contexts")
    m = m[~m["eclipse"].astype(bool)]
    out = m[keys + VIEW_COLUMNS + ["sun_x", "sun_y", "sun_z"]].copy()
    out["dpsnr"] = m["psnr"].to_numpy(float) - m["psnr_coarse"].to_numpy(float)
    return out.sort_values(keys).reset_index(drop=True)


def per_view_mean(table: pd.DataFrame, column: str) -> tuple[np.ndarray, np.ndarray]:
    """(dirs [V, 3], mean of ``column`` over the rows of each view [V]), sorted by view index."""
    g = table.groupby("view", sort=True)
    return g[VIEW_COLUMNS].first().to_numpy(float), g[column].mean().to_numpy(float)


def in_cone(dirs: np.ndarray, axis: Sequence[float], half_angle_deg: float) -> np.ndarray:
    """bool [N]: unit ``dirs`` [N, 3] within ``half_angle_deg`` of ``axis`` [3] (boundary included)."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    ang = np.degrees(np.arccos(np.clip(np.asarray(dirs, float) @ a, -1.0, 1.0)))
    return ang <= half_angle_deg + 1e-9


def lit_contexts(deltas: pd.DataFrame) -> list[int]:
    """The lit Sun contexts of a :func:`delta_psnr` table, sorted."""
    return sorted(int(c) for c in deltas["context"].unique())


def _mean(values: np.ndarray, mask: np.ndarray) -> float | None:
    """Mean of ``values[mask]``; None when the mask selects nothing."""
    return float(values[mask].mean()) if mask.any() else None


def psnr_change_summary(grids: dict[str, pd.DataFrame], deltas: dict[str, pd.DataFrame],
                        cone: tuple[Sequence[float], float]) -> dict:  # fmt: skip
    """The ``psnr`` entry of ``figures.json``: the coarse model's mean PSNR [dB] (all views, inside
    and outside the withheld ``cone`` = (axis [3], half angle [deg])), and per model of ``deltas``
    (name -> its :func:`delta_psnr` table against ``grids["coarse"]``) its mean PSNR, mean ΔPSNR
    per view over the lit contexts (all, in and outside the cone), the share of views improved and
    the mean ΔPSNR per lit context. Sphere and cone means are means over the lattice's views."""
    coarse_dirs, coarse_psnr = mean_psnr_per_view(grids["coarse"])
    inside = in_cone(coarse_dirs, *cone)
    doc = {"coarse": {"mean_psnr_db": float(coarse_psnr.mean()), "mean_psnr_db_in_cone": _mean(coarse_psnr, inside),
                      "mean_psnr_db_outside_cone": _mean(coarse_psnr, ~inside)}}  # fmt: skip
    for n, per_ctx in deltas.items():
        dirs, d = per_view_mean(per_ctx, "dpsnr")
        _, p = mean_psnr_per_view(grids[n])
        m = in_cone(dirs, *cone)
        doc[n] = {
            "mean_psnr_db": float(p.mean()),
            "mean_delta_psnr_db": float(d.mean()),
            "mean_delta_psnr_db_in_cone": _mean(d, m),
            "mean_delta_psnr_db_outside_cone": _mean(d, ~m),
            "fraction_of_views_improved": float((d > 0).mean()),
            "mean_delta_psnr_db_per_context": {
                int(c): float(v) for c, v in per_ctx.groupby("context")["dpsnr"].mean().items()
            },
        }  # fmt: skip
    return doc
