"""Stage ``mesh``: TSDF mesh of one Gaussian model, or the ground-truth floor.

Depth maps at ``mesh.n_views`` fixed full-sphere views (the dataset's camera range and framing;
the same views for every model) are fused with Open3D's ``VoxelBlockGrid``
(:mod:`splatrl.recon.tsdf`). With ``inputs["gs"]`` the depth is the model's (``mesh.depth``: median
or expected, pixels with α < ``mesh.alpha_threshold`` left out); without it, the ray tracer's own
depth at the same views, so the table shows what the meshing step alone costs.

Outputs: mesh.ply, fused_depth.png/.pdf (contact sheet of the first fused depth maps),
metrics.json (vertex/triangle counts, settings), timings.json (wall seconds).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from splatrl.core.io import write_json, write_timings
from splatrl.core.stagefiles import METRICS_FILE, read_stage_json
from splatrl.recon.config import MeshConfig
from splatrl.recon.tsdf import MESH_FILE, fuse_tsdf, gs_depth_maps, gt_depth_maps, mesh_views
from splatrl.render.dataset import META_FILE
from splatrl.target import load_target

SHEET_VIEWS = 12


def read_dataset_meta(dataset: Path) -> dict:
    """The dataset's ``meta.json`` (camera range, target radius, image size), checked."""
    path = Path(dataset) / META_FILE
    meta = read_stage_json(path, "the dataset record (JSON with camera_distance, target_radius, width, height)")
    for key in ("camera_distance", "target_radius", "width", "height"):
        if key not in meta:
            raise KeyError(f"{path} lacks key {key!r}")
    return meta


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage mesh. Reads ``cfg["mesh"]`` (:class:`MeshConfig`); ``inputs["target"]`` (span D),
    ``inputs["dataset"]`` (camera range, framing radius, image size), optional ``inputs["gs"]``
    (a GS stage folder with model.pt; absent: the ground-truth floor)."""
    from splatrl.plots.recon import plot_depth_sheet

    t_start = time.perf_counter()
    mcfg = MeshConfig.from_dict(cfg["mesh"])  # checks mesh.truncation >= mesh.voxel_size too
    for role in ("target", "dataset"):
        if role not in inputs:
            raise KeyError(f"mesh needs inputs[{role!r}], got inputs {sorted(inputs)}")
    target = load_target(inputs["target"])
    meta = read_dataset_meta(inputs["dataset"])
    span, radius, dist = float(target.span), float(meta["target_radius"]), float(meta["camera_distance"])
    width, height = mcfg.width or int(meta["width"]), mcfg.height or int(meta["height"])
    viewmats, Ks, _ = mesh_views(mcfg.n_views, dist, radius, width, height)
    t0 = time.perf_counter()
    if inputs.get("gs") is not None:
        from splatrl.gs.model import MODEL_FILE, GaussianModel

        model = GaussianModel.load(Path(inputs["gs"]) / MODEL_FILE, device="auto")  # CUDA if the job has it
        depths, _ = gs_depth_maps(model, viewmats, Ks, width, height, mcfg.depth, mcfg.alpha_threshold,
                                  z_range=(dist - radius, dist + radius), bins=mcfg.median_bins)  # fmt: skip
        source, depth_mode = f"GS model {Path(inputs['gs']).name}", mcfg.depth
    else:
        depths = gt_depth_maps(target, viewmats, Ks, width, height)
        source, depth_mode = "ground-truth ray tracer", "ray-traced"
    render_s = time.perf_counter() - t0
    voxel, trunc = mcfg.voxel_size * span, mcfg.truncation * span
    t0 = time.perf_counter()
    mesh = fuse_tsdf(depths, viewmats, Ks, voxel, trunc, dist + radius + trunc, mcfg.min_views)
    fuse_s = time.perf_counter() - t0
    out = Path(out)
    mesh.export(out / MESH_FILE)
    n = min(SHEET_VIEWS, len(depths))
    plot_depth_sheet(depths[:n], [f"view {i}" for i in range(n)], out / "fused_depth.png",
                     suptitle=f"fused depth ({depth_mode}), {source}, first {n} of {len(depths)} views")  # fmt: skip
    write_json(out / METRICS_FILE, {
        "source": "gs" if inputs.get("gs") is not None else "ground_truth",
        "depth_mode": depth_mode,
        "n_views": mcfg.n_views, "width": width, "height": height,
        "voxel_size_m": voxel, "truncation_m": trunc, "span_D_m": span,
        "n_vertices": int(len(mesh.vertices)), "n_triangles": int(len(mesh.faces)),
        "surface_area_m2": float(mesh.area),
        "valid_depth_fraction": float(np.mean(depths > 0)),
    })  # fmt: skip
    write_timings(out, {"render_s": render_s, "fuse_s": fuse_s, "stage_s": time.perf_counter() - t_start})
