"""Stage ``metrics``: surface metrics of one TSDF mesh against the ground truth, plus the held-out
photometric scores of its GS model.

The same number of points is sampled on the predicted and the ground-truth surface (seeded),
distances are taken in the common body frame with no alignment and divided by the characteristic
span D: Chamfer, HD95 and HD (the paper's eqs. 16–18), the F-score at ``metrics.fscore_threshold``
(Tanks and Temples), and the same distances and the completeness restricted to the withheld wing
(:func:`splatrl.recon.metrics.evaluate_surface`). With ``inputs["gs"]`` the PSNR fields of the GS
stage's metrics.json (held-out evaluation views, inside and outside the withheld cone) are copied.

For a refined model, ``capture_points`` says what its captures added to the initial points, and
for structure-from-motion points how near the true surface they lie (:func:`capture_cloud`).

Outputs: metrics.json, mesh_distance.png/.pdf (the mesh coloured by distance to the ground
truth), sfm_points.png (a model refined from SfM points), timings.json.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import trimesh

from splatrl.core.io import TIMINGS_FILE, write_json
from splatrl.core.stagefiles import METRICS_FILE, read_stage_json
from splatrl.recon.config import MetricsConfig
from splatrl.recon.metrics import evaluate_surface, point_to_surface, sample_surface
from splatrl.recon.shade import mesh_distance_image, wing_view_dirs
from splatrl.recon.tsdf import MESH_FILE
from splatrl.render.camera import look_at
from splatrl.render.dataset import read_meta
from splatrl.target import load_target

PHOTOMETRIC_PREFIXES = ("psnr_", "n_eval_lit", "n_in_cone", "n_out_cone")
FIGURE_VMAX = 5.0  # colour-scale top of the distance figure, in F-score thresholds
FIGURE_PX = 256


def load_mesh(folder: Path) -> trimesh.Trimesh:
    """``mesh.ply`` of a mesh stage folder (checked non-empty)."""
    path = Path(folder) / MESH_FILE
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: {folder} is not a finished mesh stage folder")
    mesh = trimesh.load(path, process=False, force="mesh")
    if len(mesh.faces) == 0:
        raise ValueError(f"{path} has no triangles")
    return mesh


def gs_metrics(gs: Path) -> dict:
    """A GS stage folder's metrics.json (checked for its PSNR fields)."""
    path = Path(gs) / METRICS_FILE
    doc = read_stage_json(path, "a GS stage folder's metrics (JSON with psnr_* fields)")
    if not any(k.startswith("psnr_") for k in doc):
        raise KeyError(f"{path} has no psnr_* field")
    return doc


def photometric_fields(m: dict) -> dict:
    """The PSNR fields (``psnr_*`` and view counts) of a GS stage folder's metrics (:func:`gs_metrics`)."""
    return {k: v for k, v in m.items() if k.startswith(PHOTOMETRIC_PREFIXES)}


def capture_cloud(gs: Path, m: dict, target, part_id: int, tol_m: float, out: Path) -> dict:
    """What a refined model's captures added to its initial points (``capture_points`` and
    ``n_capture_points`` of the refine stage's metrics ``m``), and for structure-from-motion points
    (an ``sfm_points.ply`` in ``gs``) how they lie: the share within ``tol_m`` of the true surface,
    the median distance ÷ D, the share whose nearest surface is the withheld part, and the figure
    ``sfm_points.png`` (the cloud over the ground-truth mesh). Empty for a model without captures."""
    from splatrl.gs.sfm import SFM_POINTS_FILE, SFM_REPORT_FILE, read_points

    if "capture_points" not in m:
        return {}
    doc = {"mode": m["capture_points"], "n_points": m.get("n_capture_points")}
    path = Path(gs) / SFM_POINTS_FILE
    if m["capture_points"] != "sfm" or not path.exists():
        return doc
    from splatrl.plots.recon import plot_point_cloud

    pts = read_points(path)
    report = read_stage_json(Path(gs) / SFM_REPORT_FILE, "the structure-from-motion report")
    doc.update({k: report[k] for k in ("n_pairs", "n_verified_pairs", "keypoints_per_capture", "track_length",
                                       "reprojection_error_px") if k in report})  # fmt: skip
    span = float(target.span)
    if len(pts):
        dist, face = point_to_surface(target.mesh, pts)
        doc.update(share_within_tol=float((dist <= tol_m).mean()), median_distance_D=float(np.median(dist) / span),
                   withheld_part_share=float((target.face_labels[face] == part_id).mean()))  # fmt: skip
    else:
        dist = np.zeros(0)
        doc.update(share_within_tol=None, median_distance_D=None, withheld_part_share=None)
    plot_point_cloud(target.mesh, pts, dist / span, out / "sfm_points.png",
                     title=f"structure-from-motion points of the captures: {len(pts)} points, "
                           f"{0 if doc['share_within_tol'] is None else 100 * doc['share_within_tol']:.0f} % "
                           f"within {tol_m / span:.3f} D of the surface")  # fmt: skip
    return doc


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage metrics. Reads ``cfg["metrics"]`` (:class:`MetricsConfig`) and ``cfg["seed"]`` (point
    sampling); ``inputs["mesh"]`` (mesh stage folder), ``inputs["target"]``, ``inputs["dataset"]``
    (figure framing), optional ``inputs["gs"]`` (PSNR fields)."""
    from splatrl.plots.recon import plot_mesh_distance

    t_start = time.perf_counter()
    mcfg = MetricsConfig.from_dict(cfg["metrics"])
    seed = cfg["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"config key 'seed' must be an integer, got {seed!r}")
    for role in ("mesh", "target", "dataset"):
        if role not in inputs:
            raise KeyError(f"metrics needs inputs[{role!r}], got inputs {sorted(inputs)}")
    target = load_target(inputs["target"])
    if mcfg.withheld_part not in target.label_names:
        raise ValueError(f"metrics.withheld_part {mcfg.withheld_part!r} is not a part of the target "
                         f"{inputs['target']} (parts: {target.label_names})")  # fmt: skip
    part_id = target.label_names.index(mcfg.withheld_part)
    mesh = load_mesh(inputs["mesh"])
    span = float(target.span)
    t0 = time.perf_counter()
    pred_pts, _ = sample_surface(mesh, mcfg.n_points, seed)
    gt_pts, gt_faces = sample_surface(target.mesh, mcfg.n_points, seed + 1)
    doc = evaluate_surface(pred_pts, gt_pts, target.face_labels[gt_faces], part_id, mcfg.fscore_threshold * span, span)
    distance_s = time.perf_counter() - t0
    doc = {"span_D_m": span, "withheld_part": mcfg.withheld_part, "seed": seed, **doc}
    mesh_meta = Path(inputs["mesh"]) / METRICS_FILE
    if mesh_meta.exists():
        m = read_stage_json(mesh_meta, "the mesh stage's metrics")
        doc["mesh"] = {k: m[k] for k in ("source", "depth_mode", "n_vertices", "n_triangles") if k in m}
    out = Path(out)
    if inputs.get("gs") is not None:
        gs = gs_metrics(inputs["gs"])
        doc.update(photometric_fields(gs))
        cloud = capture_cloud(Path(inputs["gs"]), gs, target, part_id, mcfg.fscore_threshold * span, out)
        if cloud:
            doc["capture_points"] = cloud
    write_json(out / METRICS_FILE, doc)

    t0 = time.perf_counter()
    meta = read_meta(inputs["dataset"])
    dirs = wing_view_dirs(target)
    images = []
    for d in dirs:
        vm, K = look_at(d, float(meta["camera_distance"]), float(meta["target_radius"]), FIGURE_PX, FIGURE_PX)
        images.append(mesh_distance_image(mesh, target.mesh, vm, K, FIGURE_PX, FIGURE_PX))
    titles = ["withheld wing, front", "withheld wing, back", "other wing, front", "other wing, back"]
    src = doc.get("mesh", {}).get("source", "mesh")
    plot_mesh_distance(images, titles, out / "mesh_distance.png", FIGURE_VMAX * mcfg.fscore_threshold, span,
                       suptitle=f"TSDF mesh ({src}) coloured by distance to the ground truth: Chamfer "
                       f"{doc['chamfer']:.4f} D, HD95 {doc['hd95']:.4f} D, F {doc['fscore']:.3f}")  # fmt: skip
    write_json(out / TIMINGS_FILE, {"distance_s": distance_s, "figure_s": time.perf_counter() - t0,
                                    "stage_s": time.perf_counter() - t_start})  # fmt: skip
