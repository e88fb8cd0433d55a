"""Capture sets: the images a rollout (or a control) takes, rendered and written in the dataset's
own format, with what each image shows.

A capture set folder holds ``images/train/*.png``, ``depth/train/*.png`` and
``transforms_train.json`` exactly as a dataset split (so :func:`splatrl.render.dataset.load_views`
reads it and a GS stage trains on it as on the coarse set), plus

* ``captures.csv`` (:data:`CAPTURE_COLUMNS`), one row per successful capture in order.

The coverage rule's view of a set (which waypoints the coarse views and then the captures
inspect, :func:`waypoint_coverage`) is computed where it is read (``table1``, ``figures``), from
``captures.csv`` and the dataset, under the one coverage rule for every kind of set. A capture
stage never reads the rule, so a setting that changes only the rule (the sensitivity study's
looser Sun angle) reruns the coverage policy and leaves every other policy's and control's
captures, and the models refined from them, shared with the base.

Images are ray traced at the dataset's resolution and zoom framing under the Sun direction of the
capture (range only decides validity, not the image).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch

from splatrl.core.image import psnr
from splatrl.env.config import CoverageConfig
from splatrl.env.coverage import fibonacci_waypoints, initial_coverage, inspected_by
from splatrl.render.camera import look_at
from splatrl.render.dataset import DatasetConfig, read_meta, view_geometry, write_split
from splatrl.render.raytrace import GroundTruthRenderer

CAPTURES_FILE = "captures.csv"
WAYPOINT_COLUMNS = ("x", "y", "z", "initial", "final")
"""Per coverage waypoint (:func:`waypoint_coverage`): unit normal x, y, z and 0/1 flags ``initial`` and ``final``."""
BUDGET_SPLIT = "train"  # the split name the capture images are written under (dataset format)

CAPTURE_COLUMNS = [
    "index", "step", "time_s", "true_anomaly", "x", "y", "z", "range_m", "view_x", "view_y", "view_z",
    "sun_x", "sun_y", "sun_z", "reward_seen", "delta_v_used", "forced", "psnr_pre", "lit_fraction",
    "mean_brightness", "wing_fraction", "wing_lit_fraction", "image",
]  # fmt: skip
"""Per capture: decision ``step``, ``time_s`` [s] since the first rollout began, ``true_anomaly``
[rad], LVLH position x, y, z [m] and ``range_m``, body-frame unit ``view_*`` (target → chaser) and
``sun_*``, ``reward_seen`` (the image reward the policy received), ``delta_v_used`` [m/s] so far,
``forced`` (1 if taken under the rollout's completion rule), ``psnr_pre`` [dB] of the GS model the
policy planned with at that view against the ground truth, ``lit_fraction`` (target pixels in
direct sunlight / target pixels), ``mean_brightness`` (mean RGB of target pixels, 0..1),
``wing_fraction`` (target pixels showing the withheld wing / target pixels), ``wing_lit_fraction``
(lit wing pixels / wing pixels; 0 when no wing is seen), ``image`` (path of its PNG)."""

WITHHELD_PART = "wing_pos"  # the target part the withheld cone is centred on


def dataset_config(dataset_dir: Path) -> DatasetConfig:
    """The :class:`DatasetConfig` a dataset folder was made with (its ``meta.json``)."""
    meta = read_meta(dataset_dir)
    return DatasetConfig.from_dict(meta["config"])


def capture_frames(view_dirs: np.ndarray, sun_dirs: np.ndarray, true_anomaly: np.ndarray, dataset_dir: Path) -> list[dict]:
    """Frames (camera, Sun, labels) of captures [K] in the dataset's framing; ``in_cone`` uses the
    dataset's withheld cone; ``context`` is -1 (not one of the dataset's Sun contexts)."""
    meta = read_meta(dataset_dir)
    axis, half = np.asarray(meta["cone_axis"], float), np.radians(meta["cone_half_angle_deg"])
    frames = []
    for v, s, nu in zip(np.asarray(view_dirs, float), np.asarray(sun_dirs, float), np.asarray(true_anomaly, float)):
        vm, K = look_at(v, float(meta["camera_distance"]), float(meta["target_radius"]), int(meta["width"]), int(meta["height"]))
        frames.append({"viewmat": vm, "K": K, "view_dir": v, "sun_dir": s.tolist(), "true_anomaly": float(nu),
                       "eclipse": False, "context": -1,
                       "in_cone": bool(meta["withheld_fraction"] > 0 and np.arccos(np.clip(v @ axis, -1, 1)) < half)})
    return frames


def image_measures(output: dict, wing_faces: np.ndarray) -> dict:
    """What one ground-truth render shows: lit fraction and mean brightness of the target pixels,
    the share of target pixels on the withheld wing and how much of that is lit."""
    mask, lit, face = output["mask"], output["lit"], output["face"]
    n = max(int(mask.sum()), 1)
    wing = mask & wing_faces[np.maximum(face, 0)]
    n_wing = int(wing.sum())
    return {
        "lit_fraction": float((lit & mask).sum() / n),
        "mean_brightness": float(output["rgb"][mask].mean()) if mask.any() else 0.0,
        "wing_fraction": n_wing / n,
        "wing_lit_fraction": float((wing & lit).sum() / n_wing) if n_wing else 0.0,
    }


def write_capture_set(out: Path, captures: pd.DataFrame, target, render_cfg: dict, dataset_dir: Path,
                      gs_model) -> pd.DataFrame:
    """Render ``captures`` (rows with view_*, sun_*, true_anomaly; other :data:`CAPTURE_COLUMNS`
    where known) into ``out`` in the dataset format, measure each image (:func:`image_measures`
    and the pre-capture PSNR of ``gs_model``), write ``captures.csv``; returns the completed
    capture table."""
    out = Path(out)
    dcfg = dataset_config(dataset_dir)
    views = captures[["view_x", "view_y", "view_z"]].to_numpy(float)
    suns = captures[["sun_x", "sun_y", "sun_z"]].to_numpy(float)
    frames = capture_frames(views, suns, captures["true_anomaly"].to_numpy(float), dataset_dir)
    renderer = GroundTruthRenderer(target, **render_cfg)
    wing_faces = np.asarray(target.face_labels) == target.label_names.index(WITHHELD_PART)
    measures: list[dict] = []

    def measure(i, frame, output):
        with torch.no_grad():
            pred = gs_model.render(frame["viewmat"], frame["K"], dcfg.width, dcfg.height, frame["sun_dir"])["rgb"]
        measures.append({**image_measures(output, wing_faces), "psnr_pre": psnr(pred.clamp(0, 1).cpu().numpy(), output["rgb"]),
                         "image": f"images/{BUDGET_SPLIT}/{i:04d}.png"})  # fmt: skip

    write_split(out, BUDGET_SPLIT, frames, renderer, dcfg, on_render=measure)
    table = captures.reset_index(drop=True).copy()
    for col, values in pd.DataFrame(measures).items():
        table[col] = values.to_numpy()
    table["index"] = np.arange(len(table))
    for col in CAPTURE_COLUMNS:
        if col not in table:
            table[col] = np.nan if col not in ("forced",) else 0
    table = table[CAPTURE_COLUMNS]
    table.to_csv(out / CAPTURES_FILE, index=False, float_format="%.9g")
    return table


def waypoint_coverage(captures: pd.DataFrame, dataset_dir: Path, cfg: CoverageConfig) -> tuple[pd.DataFrame, np.ndarray]:
    """The coverage rule ``cfg`` applied to a capture set: the waypoints (:data:`WAYPOINT_COLUMNS`;
    ``initial``: inspected by the dataset's coarse training views, ``final``: once the set's
    captures are added) and, per capture row in order, the waypoints it newly inspects (int [K],
    counted along the set as the coverage env counts them)."""
    initial = initial_coverage(*view_geometry(dataset_dir, "train"), cfg)
    normals = fibonacci_waypoints(cfg.n_waypoints)
    views = captures[["view_x", "view_y", "view_z"]].to_numpy(float).reshape(-1, 3)
    suns = captures[["sun_x", "sun_y", "sun_z"]].to_numpy(float).reshape(-1, 3)
    hits = inspected_by(views, suns, normals, cfg)
    inspected, new = initial.copy(), np.zeros(len(views), int)
    for k, hit in enumerate(hits):
        new[k] = int((hit & ~inspected).sum())
        inspected |= hit
    values = (normals[:, 0], normals[:, 1], normals[:, 2], initial.astype(int), inspected.astype(int))
    return pd.DataFrame(dict(zip(WAYPOINT_COLUMNS, values))), new


def capture_set_summary(table: pd.DataFrame, waypoints: pd.DataFrame | None = None) -> dict:
    """Means a reader compares capture sets by (brightness, lit and wing fractions, PSNR before
    capture, in-cone share is in the views) and the final coverage of the waypoints."""
    doc = {c if c.startswith("mean_") else f"mean_{c}": float(table[c].mean())
           for c in ("psnr_pre", "lit_fraction", "mean_brightness", "wing_fraction", "wing_lit_fraction")}
    doc["n_captures"] = int(len(table))
    doc["n_forced"] = int(table["forced"].sum())
    if waypoints is not None:
        doc["waypoints_initial"] = float(waypoints["initial"].mean())
        doc["waypoints_final"] = float(waypoints["final"].mean())
    return doc


def angular_overlap(a: np.ndarray, b: np.ndarray, deg: float = 15.0) -> float:
    """Fraction of directions in ``a`` [K,3] within ``deg`` degrees of some direction in ``b`` [M,3]."""
    a, b = np.asarray(a, float).reshape(-1, 3), np.asarray(b, float).reshape(-1, 3)
    if len(a) == 0 or len(b) == 0:
        return 0.0
    return float(((a @ b.T).max(axis=1) >= np.cos(np.radians(deg))).mean())


def compare_capture_sets(folders: dict[str, Path], cone_axis, cone_half_angle_deg: float, dataset_dir: Path,
                         coverage_cfg: CoverageConfig, deg: float = 15.0):
    """Whether capture sets looked at different things: per set (label → capture-set folder), the
    means of :func:`capture_set_summary`, the share of captures inside the withheld cone and the
    final waypoint coverage under ``coverage_cfg`` (:func:`waypoint_coverage` on ``dataset_dir``'s
    coarse views); and the matrix ``overlap[a][b]`` = share of a's captures within ``deg`` degrees
    of one of b's. Returns (summary DataFrame, overlap DataFrame)."""
    axis = np.asarray(cone_axis, float)
    dirs, rows = {}, []
    for label, folder in folders.items():
        table = pd.read_csv(Path(folder) / CAPTURES_FILE)
        dirs[label] = table[["view_x", "view_y", "view_z"]].to_numpy(float)
        in_cone = np.degrees(np.arccos(np.clip(dirs[label] @ axis, -1, 1))) < cone_half_angle_deg
        rows.append({"set": label, **capture_set_summary(table, waypoint_coverage(table, dataset_dir, coverage_cfg)[0]),
                     "in_cone_fraction": float(in_cone.mean()) if len(in_cone) else 0.0})  # fmt: skip
    overlap = pd.DataFrame({b: {a: angular_overlap(dirs[a], dirs[b], deg) for a in dirs} for b in dirs})
    overlap.index.name = f"share of row set within {deg:g} deg of column set"
    return pd.DataFrame(rows), overlap
