"""Capture sets without a policy and without dynamics (the ``control`` stage's algorithms).

* ``random`` (``random-31``, a control): view directions uniform over the full sphere and true
  anomalies uniform over the lit part of the orbit (seeded), kept only when at least
  ``novelty_deg`` from every earlier one, as a policy's successful captures are
  (:func:`random_views`).
* ``oracle`` (``oracle-31``, an upper reference): the (Sun context, view direction) pairs of the
  coarse model's measured PSNR grid with the highest reward (eq. 10), taken greedily, each view at
  least ``novelty_deg`` from the views already taken (:func:`oracle_views`).

:func:`control_captures` gives either as capture requests for
:func:`splatrl.rl.captures.write_capture_set`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from splatrl.core.stagefiles import stage_file_error
from splatrl.core.variants import CONTROL_RULES
from splatrl.orbit.config import OrbitConfig
from splatrl.orbit.sun import in_eclipse, sun_direction_body
from splatrl.reward.psnr import GRID_FILE

LABELS = {  # the "label" of a control folder's metrics.json
    "random": "control: random views, no dynamics, no policy",
    "oracle": "upper reference: greedy by the coarse model's measured PSNR-grid reward, no dynamics, no policy",
}
ORACLE_COLUMNS = ("context", "true_anomaly", "eclipse", "sun_x", "sun_y", "sun_z", "view", "view_x", "view_y",
                  "view_z", "psnr", "reward")  # fmt: skip
"""Columns of the PSNR grid the oracle reads (:data:`splatrl.reward.psnr.GRID_COLUMNS` holds them)."""


def random_views(n: int, novelty_deg: float, orbit: OrbitConfig, seed: int, max_draws: int = 100_000) -> pd.DataFrame:
    """``n`` mutually novel uniform view directions with uniform lit true anomalies: columns
    true_anomaly [rad], view_x..z, sun_x..z (body frame)."""
    rng = np.random.default_rng([int(seed), 31])
    cos_novel = math.cos(math.radians(novelty_deg))
    views, nus = [], []
    for _ in range(max_draws):
        if len(views) == n:
            break
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        nu = rng.uniform(0.0, 2 * math.pi)
        if in_eclipse(nu, orbit.altitude_m, orbit.sun_longitude, orbit.sun_elevation):
            continue
        if views and float(np.max(np.asarray(views) @ v)) > cos_novel:
            continue
        views.append(v)
        nus.append(nu)
    if len(views) < n:
        raise RuntimeError(f"control: found only {len(views)} of {n} mutually novel views ({novelty_deg} deg) in {max_draws} draws")
    views, nus = np.asarray(views), np.asarray(nus)
    suns = sun_direction_body(nus, orbit.sun_longitude, orbit.sun_elevation)
    return pd.DataFrame({"true_anomaly": nus, "view_x": views[:, 0], "view_y": views[:, 1], "view_z": views[:, 2],
                         "sun_x": suns[:, 0], "sun_y": suns[:, 1], "sun_z": suns[:, 2]})  # fmt: skip


def read_grid_for_oracle(folder: Path) -> pd.DataFrame:
    """The ``psnr_grid.csv`` of a ``psnr_grid`` stage folder, checked for :data:`ORACLE_COLUMNS`
    and a finite reward in every lit row; StageFileError naming the file and what is wrong."""
    path = Path(folder) / GRID_FILE
    expected = f"a PSNR-grid table (CSV with columns {', '.join(ORACLE_COLUMNS)})"
    try:
        grid = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError) as e:
        raise stage_file_error(path, expected, e) from e
    missing = [c for c in ORACLE_COLUMNS if c not in grid.columns]
    if missing:
        raise stage_file_error(path, expected, f"missing column(s) {missing}")
    grid["eclipse"] = grid["eclipse"].astype(bool)
    bad = ~grid["eclipse"] & ~np.isfinite(grid["reward"].to_numpy(float))
    if bad.any():
        raise stage_file_error(path, expected + " with a finite reward in every lit row", f"{int(bad.sum())} lit row(s) without")
    return grid


def oracle_views(grid: pd.DataFrame, n: int, novelty_deg: float) -> pd.DataFrame:
    """The greedy oracle: ``n`` lit (context, view) rows of a PSNR grid, by reward, mutually novel.

    Repeatedly takes the lit row with the highest ``reward`` whose view direction is at least
    ``novelty_deg`` from every view already taken. Ties (eq. 10 saturates at 1 below 20 dB) go to
    the lower ``psnr`` [dB] (the larger error), then the lower context and view index.
    ``grid``: rows per (Sun context, view direction) with :data:`ORACLE_COLUMNS`. Returns columns
    true_anomaly [rad], view_x..z, sun_x..z (body frame), context, view, reward_seen (the grid's
    reward of the pair), in the order taken; RuntimeError if fewer than ``n`` qualify.
    """
    lit = grid[~grid["eclipse"].astype(bool)]
    order = lit.sort_values(["reward", "psnr", "context", "view"], ascending=[False, True, True, True], kind="mergesort",
                            na_position="last")  # fmt: skip
    views = order[["view_x", "view_y", "view_z"]].to_numpy(float)
    views = views / np.linalg.norm(views, axis=1, keepdims=True)
    cos_novel = math.cos(math.radians(novelty_deg))
    taken: list[int] = []
    for i, v in enumerate(views):
        if len(taken) == n:
            break
        if taken and float(np.max(views[taken] @ v)) > cos_novel:
            continue
        taken.append(i)
    if len(taken) < n:
        raise RuntimeError(f"control (oracle): the PSNR grid has only {len(taken)} of {n} mutually novel lit views "
                           f"({novelty_deg} deg; {lit['view'].nunique()} directions x {lit['context'].nunique()} lit contexts)")  # fmt: skip
    rows = order.iloc[taken]
    return pd.DataFrame({"true_anomaly": rows["true_anomaly"].to_numpy(float), "view_x": views[taken, 0],
                         "view_y": views[taken, 1], "view_z": views[taken, 2],
                         "sun_x": rows["sun_x"].to_numpy(float), "sun_y": rows["sun_y"].to_numpy(float),
                         "sun_z": rows["sun_z"].to_numpy(float), "context": rows["context"].to_numpy(int),
                         "view": rows["view"].to_numpy(int), "reward_seen": rows["reward"].to_numpy(float)})  # fmt: skip


def control_captures(kind: str, n: int, novelty_deg: float, seed: int, orbit: OrbitConfig | None = None,
                     grid: pd.DataFrame | None = None) -> tuple[pd.DataFrame, dict]:  # fmt: skip
    """The ``n`` capture requests of a control of ``kind`` and what to report of their choice.

    ``random`` needs ``orbit`` (:func:`random_views`, seeded by ``seed``), ``oracle`` the coarse
    model's PSNR ``grid`` (:func:`oracle_views`). Returns (requests: true_anomaly, view_x..z,
    sun_x..z, with ``step`` 0..n-1, ``delta_v_used`` 0 and ``forced`` 0; extra ``metrics.json``
    fields: for the oracle the mean grid reward of the chosen pairs and their Sun contexts).
    """
    if kind not in CONTROL_RULES:
        raise ValueError(f"control: variant kind must be one of {CONTROL_RULES}, got {kind!r}")
    extra = {}
    if kind == "random":
        caps = random_views(n, novelty_deg, orbit, seed)
    else:
        chosen = oracle_views(grid, n, novelty_deg)
        extra = {"mean_reward_seen": float(chosen["reward_seen"].mean()),
                 "contexts_used": sorted({int(c) for c in chosen["context"]})}  # fmt: skip
        caps = chosen.drop(columns=["context", "view"])
    return caps.assign(step=np.arange(len(caps)), delta_v_used=0.0, forced=0), extra
