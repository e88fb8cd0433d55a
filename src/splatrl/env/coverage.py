"""Coverage-baseline waypoints and inspection rule (Stephenson et al.; bsk_rl RSO-inspection semantics).

``n`` Fibonacci waypoints on the unit sphere carry outward normals. A valid capture (range and
eclipse, eq. 15) with view direction v and Sun direction s inspects every waypoint whose normal
n̂ satisfies n̂·v ≥ cos(view angle) and n̂·s ≥ cos(Sun angle). The same rule applied to the
coarse-GS training views gives the coverage state at the start of an episode.
"""

from __future__ import annotations

import math

import numpy as np

from splatrl.env.config import CoverageConfig


def fibonacci_waypoints(n: int) -> np.ndarray:
    """``n`` near-uniform unit vectors on the sphere (golden-angle spiral), shape [n, 3].

    Point k has z = 1 − (2k + 1)/n and azimuth k·π(3 − √5); on a unit sphere the outward normal
    of a waypoint equals its position.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"number of waypoints must be an int >= 1, got {n!r}")
    k = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * k + 1.0) / n
    rho = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


def inspected_by(
    view_dirs: np.ndarray, sun_dirs: np.ndarray, normals: np.ndarray, cfg: CoverageConfig
) -> np.ndarray:
    """Which waypoints each lit, valid view inspects: bool [N, W].

    ``view_dirs`` [N, 3] (unit, target→camera) and ``sun_dirs`` [N, 3] (unit) in the body frame,
    ``normals`` [W, 3] unit waypoint normals. Validity (range, eclipse) is the caller's filter.
    """
    view_dirs = np.asarray(view_dirs, dtype=np.float64)
    sun_dirs = np.asarray(sun_dirs, dtype=np.float64)
    if view_dirs.ndim != 2 or view_dirs.shape[1] != 3 or sun_dirs.shape != view_dirs.shape:
        raise ValueError(f"view_dirs and sun_dirs must both be [N, 3], got {view_dirs.shape} and {sun_dirs.shape}")
    cos_view = math.cos(math.radians(cfg.view_angle_deg))
    cos_sun = math.cos(math.radians(cfg.sun_angle_deg))
    return (view_dirs @ normals.T >= cos_view) & (sun_dirs @ normals.T >= cos_sun)


def initial_coverage(
    view_dirs: np.ndarray,
    sun_dirs: np.ndarray,
    eclipse: np.ndarray,
    cfg: CoverageConfig,
) -> np.ndarray:
    """Waypoints already inspected by the coarse-GS training views: bool [cfg.n_waypoints].

    ``view_dirs`` [N, 3] body-frame unit target→camera directions, ``sun_dirs`` [N, 3] body-frame
    unit Sun directions, ``eclipse`` bool [N]. Views in eclipse inspect nothing (the capture rule);
    the training images are framed at any range, so range does not enter. Accepts N = 0.
    """
    view_dirs = np.asarray(view_dirs, dtype=np.float64).reshape(-1, 3)
    sun_dirs = np.asarray(sun_dirs, dtype=np.float64).reshape(-1, 3)
    eclipse = np.asarray(eclipse, dtype=bool)
    n = view_dirs.shape[0]
    if sun_dirs.shape != (n, 3) or eclipse.shape != (n,):
        raise ValueError(
            f"need view_dirs [N, 3], sun_dirs [N, 3], eclipse [N]; got {view_dirs.shape}, {sun_dirs.shape}, {eclipse.shape}"
        )
    lit = ~eclipse
    hits = inspected_by(view_dirs[lit], sun_dirs[lit], fibonacci_waypoints(cfg.n_waypoints), cfg)
    return hits.any(axis=0)


def initial_coverage_from_views(views, cfg: CoverageConfig) -> np.ndarray:
    """:func:`initial_coverage` of a ``splatrl.render.dataset.Views`` (fields view_dirs, sun_dirs, eclipse)."""
    return initial_coverage(views.view_dirs, views.sun_dirs, views.eclipse, cfg)
