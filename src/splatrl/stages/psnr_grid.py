"""Stage ``psnr_grid``: render a trained GS model and the ground truth over the dataset's Sun
contexts × a Fibonacci lattice of full-sphere view directions; write ``psnr_grid.csv`` (eqs. 9–10)
and, on the same lattice from the same ground-truth renders, the geometric error grid
``geo_grid.csv`` (:mod:`splatrl.reward.geo`: the share of the visible target that is lit and wrong
in the GS model; the GS median depth is rendered once per view, since geometry has no Sun)."""

from __future__ import annotations

import functools
import time
from pathlib import Path

import numpy as np

from splatrl.core.io import write_json, write_timings
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.gs import raster
from splatrl.reward.config import GeoGridConfig, PSNRGridConfig
from splatrl.reward.geo import GEO_GRID_FILE, GeoGrid, wrong_pixels
from splatrl.render.dataset import read_meta
from splatrl.reward.psnr import GRID_FILE, GRID_META_FILE, compute_psnr_grid


def gs_render_fn(model):
    """Adapt a :class:`splatrl.gs.model.GaussianModel` to the ``render_pred`` callable of the grid.

    Returns ``f(viewmat [4,4], K [3,3], width, height, sun_dir [3]) -> rgb numpy [H,W,3]``, rendered
    without autograd (the grid only measures).
    """
    import torch

    def render(viewmat, K, width, height, sun_dir):
        with torch.no_grad():
            rgb = model.render(viewmat, K, width, height, sun_dir)["rgb"]
        return rgb.detach().cpu().numpy() if hasattr(rgb, "detach") else np.asarray(rgb)

    return render


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``psnr_grid``: PSNR and reward of ``inputs["gs"]/model.pt`` per Sun context × view direction.

    Reads ``cfg["psnr_grid"]`` (:class:`PSNRGridConfig`) and ``cfg["render"]`` (ground-truth
    renderer options); ``inputs``: ``gs`` (folder with ``model.pt``), ``target``, ``dataset``
    (its ``meta.json`` gives the Sun contexts, camera distance, target radius and image size).
    Writes ``psnr_grid.csv`` (:data:`GRID_COLUMNS`), ``grid_meta.json`` (the dataset's orbit, which
    the reward model's eclipse gate needs, and the grid's settings), ``metrics.json`` and
    ``timings.json`` (render times); ``geo_grid.csv`` (:data:`splatrl.reward.geo.GEO_COLUMNS`,
    settings ``cfg["geo_grid"]``, :class:`GeoGridConfig`).
    """
    from splatrl.gs.model import MODEL_FILE, GaussianModel
    from splatrl.recon.tsdf import gs_depth_maps, gt_depth_maps
    from splatrl.render import GroundTruthRenderer
    from splatrl.render.camera import fibonacci_sphere, look_at
    from splatrl.target import load_target

    t_start = time.perf_counter()
    gcfg = PSNRGridConfig.from_dict(cfg["psnr_grid"])
    geo_cfg = GeoGridConfig.from_dict(cfg["geo_grid"])
    meta = read_meta(inputs["dataset"])
    width = gcfg.width or int(meta["width"])
    height = gcfg.height or int(meta["height"])
    target = load_target(inputs["target"])
    gt = GroundTruthRenderer(target, **(cfg["render"]))
    model = GaussianModel.load(Path(inputs["gs"]) / MODEL_FILE, device="auto")  # CUDA if the job has it

    def render_gt(viewmat, K, w, h, sun_dir):
        o = gt.render(viewmat, K, w, h, sun_dir)
        return {"rgb": o["rgb"], "mask": o["mask"], "lit": o["lit"]}

    camera = functools.partial(
        look_at, distance=float(meta["camera_distance"]), radius=float(meta["target_radius"]), width=width, height=height
    )
    views = fibonacci_sphere(gcfg.n_views)
    with raster.render_threads():
        t0 = time.perf_counter()
        # W per view: the GS geometry against the ground truth's depth (no Sun), with the mesh
        # stage's depth renderers (median GS depth, pixels below the opacity threshold left out)
        z_mid, r = float(meta["camera_distance"]), float(target.radius)
        cams = [camera(v) for v in views]
        vms, Ks = np.stack([c[0] for c in cams]), np.stack([c[1] for c in cams])
        gs_z, gs_a = gs_depth_maps(model, vms, Ks, width, height, "median", geo_cfg.alpha_threshold,
                                   (z_mid - r, z_mid + r), geo_cfg.median_bins)  # fmt: skip
        gt_z = gt_depth_maps(target, vms, Ks, width, height)
        tol = geo_cfg.depth_tol * float(target.span)
        wrong = [wrong_pixels(gs_z[i], gs_a[i], gt_z[i], gt_z[i] > 0, tol, geo_cfg.alpha_threshold)
                 for i in range(len(views))]  # fmt: skip
        n_target = int((gt_z > 0).sum())
        geo_depth_s = time.perf_counter() - t0
        geo = GeoGrid(wrong, views, geo_cfg.error_low, geo_cfg.error_high)
        table, timing = compute_psnr_grid(
            gs_render_fn(model), render_gt, camera, meta["sun_contexts"], views,
            width, height, gcfg.psnr_low_db, gcfg.psnr_high_db, progress=True, measure=gcfg.measure,
            on_gt=lambda ctx, vi, o: geo.add_eclipse(ctx, vi) if o is None else geo.add(ctx, vi, o),
        )  # fmt: skip
    out = Path(out)
    table.to_csv(out / GRID_FILE, index=False, float_format="%.9g")
    geo_table = geo.table()
    geo_table.to_csv(out / GEO_GRID_FILE, index=False, float_format="%.9g")
    write_json(
        out / GRID_META_FILE,
        {
            "orbit": meta["orbit"],
            "psnr_grid": vars(gcfg),
            "width": width,
            "height": height,
            "camera_distance": meta["camera_distance"],
            "target_radius": meta["target_radius"],
        },
    )
    total_s = time.perf_counter() - t_start
    per_ctx = table.groupby("context").agg(psnr=("psnr", "mean"), reward=("reward", "mean"), eclipse=("eclipse", "first"))
    n = max(timing["n_rendered"], 1)
    write_timings(
        out,
        {
            "total_s": total_s,
            "render_pred_s": timing["render_pred_s"],
            "render_gt_s": timing["render_gt_s"],
            "ms_per_pred_render": 1e3 * timing["render_pred_s"] / n,
            "ms_per_gt_render": 1e3 * timing["render_gt_s"] / n,
            "geo_depth_s": geo_depth_s,
        },
    )
    write_json(
        out / METRICS_FILE,
        {
            "n_rendered": timing["n_rendered"],
            "n_contexts": int(per_ctx.shape[0]),
            "n_eclipse_contexts": int(per_ctx["eclipse"].sum()),
            "n_views": gcfg.n_views,
            "width": width,
            "height": height,
            "mean_psnr_db": float(table["psnr"].mean()),  # lit contexts only (eclipse PSNR is NaN)
            "mean_reward": float(table["reward"].mean()),
            "mean_psnr_db_per_context": {int(k): float(v) for k, v in per_ctx["psnr"].items()},
            "mean_reward_per_context": {int(k): float(v) for k, v in per_ctx["reward"].items()},
            "mean_geo_error": float(geo_table["error"].mean()),  # lit contexts only
            "mean_geo_reward": float(geo_table["reward"].mean()),
            "geo_wrong_share_of_target": float(sum(int(w.sum()) for w in wrong) / max(1, n_target)),  # lit or not
        },
    )
