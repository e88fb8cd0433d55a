"""Stage ``control``: capture sets without a policy and without dynamics, of two kinds.

* ``random`` (``random-31``, a control): 31 view directions uniform over the full sphere and true
  anomalies uniform over the lit part of the orbit (seeded by the config's ``seed``), kept only
  when at least ``env.novelty_deg`` from every earlier one, as a policy's successful captures are.
  It answers whether either policy beats 31 arbitrary extra images.
* ``oracle`` (``oracle-31``, an upper reference): the 31 (Sun context, view direction) pairs of
  the coarse model's measured PSNR grid with the highest reward (eq. 10), taken greedily, each
  view at least ``env.novelty_deg`` from the views already taken; Sun direction and true anomaly
  are those of the pair's context. It is what a planner with the measured error map and free
  motion could take: no dynamics, no policy, lit contexts only (eclipse rows have reward 0).

Every output labels the set (``kind``), with no trajectory and zero ΔV. Inputs: ``gs``
(pre-capture PSNR), ``target``, ``dataset``, and for ``oracle`` ``psnr_grid`` (the coarse model's
``psnr_grid`` stage folder). Outputs: the capture set (:mod:`splatrl.rl.captures`) and ``metrics.json``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from splatrl.core.io import write_json
from splatrl.env.config import CoverageConfig, EnvConfig
from splatrl.orbit.config import OrbitConfig
from splatrl.orbit.sun import in_eclipse, sun_direction_body
from splatrl.rl.captures import WAYPOINTS_FILE, capture_set_summary, write_capture_set

KINDS = ("random", "oracle")
LABELS = {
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
    from splatrl.core.stagefiles import stage_file_error
    from splatrl.reward.psnr import GRID_FILE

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


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    from splatrl.gs.model import MODEL_FILE, GaussianModel
    from splatrl.target import load_target

    kind = cfg["variant"]["kind"]
    if kind not in KINDS:
        raise ValueError(f"control: variant kind must be one of {KINDS}, got {kind!r}")
    ecfg = EnvConfig.from_dict(cfg["env"])
    seed = int(cfg["seed"])
    extra = {}
    if kind == "random":
        caps = random_views(ecfg.budget, ecfg.novelty_deg, OrbitConfig.from_dict(cfg["orbit"]), seed)
    else:
        if "psnr_grid" not in inputs:
            raise KeyError(f"control (oracle) needs input 'psnr_grid' (the coarse model's psnr_grid folder), got {sorted(inputs)}")
        chosen = oracle_views(read_grid_for_oracle(inputs["psnr_grid"]), ecfg.budget, ecfg.novelty_deg)
        extra = {"mean_reward_seen": float(chosen["reward_seen"].mean()),
                 "contexts_used": sorted({int(c) for c in chosen["context"]})}  # fmt: skip
        caps = chosen.drop(columns=["context", "view"])
    caps = caps.assign(step=np.arange(len(caps)), delta_v_used=0.0, forced=0)
    out = Path(out)
    gs = GaussianModel.load(Path(inputs["gs"]) / MODEL_FILE)
    table = write_capture_set(out, caps, load_target(inputs["target"]), cfg["render"], Path(inputs["dataset"]), gs,
                              CoverageConfig.from_dict(cfg["coverage"]))  # fmt: skip
    write_json(out / "metrics.json", {
        "kind": kind, "iteration": 1, "seed": seed, "label": LABELS[kind],
        "delta_v_used": 0.0, "delta_v_total": 0.0, "event": "", "budget": int(ecfg.budget), **extra,
        **capture_set_summary(table, pd.read_csv(out / WAYPOINTS_FILE)),
    })  # fmt: skip
