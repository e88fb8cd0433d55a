"""Rollout and control folders as tables, and what they show: when each coverage waypoint was first
inspected (the coverage rule applied to the captures), the best-lit capture, and the per-folder
summary of ``figures.json``.

A rollout folder (stage ``rollout``) is a capture set (:mod:`splatrl.rl.captures`: ``captures.csv``,
images) plus the episode's tables :data:`TRAJECTORY_FILE`,
:data:`DECISIONS_FILE` and :data:`ATTEMPTS_FILE` and its ``metrics.json``; a control folder (stage
``control``) is a capture set and ``metrics.json`` without dynamics.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
from PIL import Image

from splatrl.core.stagefiles import METRICS_FILE
from splatrl.env.config import CoverageConfig
from splatrl.rl.captures import CAPTURE_COLUMNS, CAPTURES_FILE, waypoint_coverage

TRAJECTORY_FILE = "trajectory.csv"
"""A rollout folder's dense trajectory (:data:`TRAJECTORY_COLUMNS`, every ``rollout.dense_dt_s``)."""
TRAJECTORY_COLUMNS = ("time_s", "x", "y", "z", "vx", "vy", "vz")
"""``time_s`` [s] since the first rollout began, LVLH position x, y, z [m] and velocity vx, vy, vz [m/s]."""
DECISIONS_FILE = "decisions.csv"
"""A rollout folder's decisions (:class:`splatrl.env.rollout.EpisodeResult`'s ``decisions``)."""
ATTEMPTS_FILE = "attempts.csv"
"""A rollout folder's capture requests (:data:`splatrl.env.rollout.ATTEMPT_COLUMNS`)."""


@dataclass
class Rollout:
    """The tables of one rollout (or control) folder.

    captures: one row per successful capture (:data:`splatrl.rl.captures.CAPTURE_COLUMNS`),
        sorted by ``index``; positions [m] LVLH = body frame, directions unit body frame.
    waypoints: [W] rows of unit normals x, y, z and 0/1 flags initial, final under the coverage
        rule (:func:`splatrl.rl.captures.waypoint_coverage`); captures then has ``waypoints_new``
        (waypoints each capture newly inspects). None when loaded without a rule.
    trajectory: dense LVLH samples (:data:`TRAJECTORY_COLUMNS`); None for a control, which has no
        dynamics.  metrics: the folder's ``metrics.json``.
    """

    label: str
    folder: Path
    captures: pd.DataFrame
    waypoints: pd.DataFrame | None
    trajectory: pd.DataFrame | None
    metrics: dict

    def image(self, row: int) -> np.ndarray:
        """The captured image of capture row ``row`` as an RGB(A) array [H, W, C]."""
        path = self.folder / str(self.captures["image"].iloc[row])
        if not path.exists():
            raise FileNotFoundError(f"{path} ({CAPTURES_FILE} row {row}, column image) not found")
        return np.asarray(Image.open(path))


def read_table(path: Path, columns: Sequence[str]) -> pd.DataFrame:
    """Read a CSV and check that it has ``columns``; errors name the file and the missing columns."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} not found")
    table = pd.read_csv(path)
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing}")
    return table


def load_rollout(folder: Path, label: str, dynamics: bool = True, coverage: tuple[Path, CoverageConfig] | None = None) -> Rollout:
    """Load a rollout folder (``dynamics``: with :data:`TRAJECTORY_FILE`) or a control folder
    (without); with ``coverage`` = (dataset folder, rule), its waypoints under that rule."""
    folder = Path(folder)
    metrics_path = folder / METRICS_FILE
    if not metrics_path.exists():
        raise FileNotFoundError(f"{metrics_path} not found: {folder} is not a finished rollout/control folder")
    captures = read_table(folder / CAPTURES_FILE, CAPTURE_COLUMNS).sort_values("index").reset_index(drop=True)
    trajectory = read_table(folder / TRAJECTORY_FILE, TRAJECTORY_COLUMNS) if dynamics else None
    waypoints = None
    if coverage is not None:
        waypoints, new = waypoint_coverage(captures, *coverage)
        captures = captures.assign(waypoints_new=new)
    return Rollout(
        label=label,
        folder=folder,
        captures=captures,
        waypoints=waypoints,
        trajectory=trajectory,
        metrics=json.loads(metrics_path.read_text()),
    )


def vectors(table: pd.DataFrame, prefix: str = "") -> np.ndarray:
    """Columns ``<prefix>_x/y/z`` (or x/y/z for ``prefix=""``) as float [N, 3]."""
    names = [f"{prefix}_{a}" if prefix else a for a in "xyz"]
    return table[names].to_numpy(float)


def waypoint_classes(rollouts: Sequence[Rollout]) -> np.ndarray:
    """Class per waypoint, int [W]: 0 not inspected, 1 initially, k + 2 first by ``rollouts[k]``.

    Uses each folder's ``final`` flags; the initial flags are the first rollout's.
    """
    missing = [r.label for r in rollouts if r.waypoints is None]
    if missing:
        raise ValueError(f"rollouts {missing} were loaded without a coverage rule (load_rollout(coverage=...))")
    wp0 = rollouts[0].waypoints
    cls = np.where(wp0["initial"].to_numpy(bool), 1, 0)
    for k, r in enumerate(rollouts):
        if len(r.waypoints) != len(wp0):
            raise ValueError(
                f"{r.label} ({r.folder}) has {len(r.waypoints)} waypoints, {rollouts[0].label} ({rollouts[0].folder}) {len(wp0)}"
            )
        cls = np.where((cls == 0) & r.waypoints["final"].to_numpy(bool), k + 2, cls)
    return cls


def best_capture(rollout: Rollout) -> int | None:
    """Row of the capture with the highest lit fraction (the first one on ties); None without captures."""
    lit = rollout.captures["lit_fraction"].to_numpy(float)
    return int(np.nanargmax(lit)) if np.isfinite(lit).any() else None


def rollout_summary(r: Rollout) -> dict:
    """What one folder's captures show (a ``policies`` entry of ``figures.json``): capture count,
    mean lit fraction and brightness, the best-lit capture (:func:`best_capture`), waypoints
    inspected initially and finally (when loaded with a coverage rule), ΔV [m/s] and duration [s]
    from ``metrics.json``; with a trajectory its range span [m]."""
    caps = r.captures
    row = best_capture(r)
    doc = {
        "n_captures": int(len(caps)),
        "mean_lit_fraction": float(caps["lit_fraction"].mean()),
        "mean_brightness": float(caps["mean_brightness"].mean()),
        "best_capture_index": None if row is None else int(caps["index"].iloc[row]),
        "best_lit_fraction": None if row is None else float(caps["lit_fraction"].iloc[row]),
        "best_image": None if row is None else str(caps["image"].iloc[row]),
        "delta_v_used_mps": r.metrics.get("delta_v_used"),
        "duration_s": r.metrics.get("duration_s"),
    }
    if r.waypoints is not None:
        doc |= {"waypoints_initial": int(r.waypoints["initial"].sum()), "waypoints_final": int(r.waypoints["final"].sum())}
    if r.trajectory is not None:
        rng_m = np.linalg.norm(vectors(r.trajectory), axis=1)
        doc |= {"range_min_m": float(rng_m.min()), "range_max_m": float(rng_m.max())}
    return doc
