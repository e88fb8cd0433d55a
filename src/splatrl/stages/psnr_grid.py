"""Stage ``psnr_grid``: render a trained GS model over the dataset's Sun contexts × a Fibonacci
lattice of full-sphere view directions and score it against the lattice's stored ground truth
(stage ``lattice_gt``, :mod:`splatrl.reward.lattice`); write ``psnr_grid.csv`` (eqs. 9–10) and, on
the same lattice, the geometric error grid ``geo_grid.csv`` (:mod:`splatrl.reward.geo`: the share of
the visible target that is lit and wrong in the GS model; the GS median depth is rendered once per
view, since geometry has no Sun). The GS renders take the forward-only path
(:class:`splatrl.gs.infer.Renderer`): one projection per view for all its Sun contexts."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from splatrl.core.io import write_json, write_timings
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.gs import raster
from splatrl.reward.config import GeoGridConfig, PSNRGridConfig
from splatrl.reward.geo import GEO_GRID_FILE, GeoGrid, wrong_pixels
from splatrl.render.dataset import read_meta
from splatrl.reward.lattice import LatticeGT, lattice_cameras, lattice_size, lit_contexts
from splatrl.reward.psnr import GRID_FILE, GRID_META_FILE, compute_psnr_grid


def gs_render_fn(model):
    """Adapt a :class:`splatrl.gs.model.GaussianModel` to the ``render_pred`` callable of the grid.

    Returns ``f(viewmat [4,4], K [3,3], width, height, sun_dir [3]) -> rgb numpy [H,W,3]``, rendered
    without autograd through the model's own render (the path training takes; the stage renders
    through :func:`gs_render_suns_fn`, which gives the same pixels).
    """
    import torch

    def render(viewmat, K, width, height, sun_dir):
        with torch.no_grad():
            rgb = model.render(viewmat, K, width, height, sun_dir)["rgb"]
        return rgb.detach().cpu().numpy() if hasattr(rgb, "detach") else np.asarray(rgb)

    return render


def gs_render_suns_fn(model):
    """The ``render_pred_suns`` callable of the grid for a GaussianModel:
    ``f(viewmat, K, width, height, sun_dirs [S,3]) -> rgb [S,H,W,3]`` by the forward-only path
    (:meth:`splatrl.gs.infer.Renderer.render_suns`), the pixels of :func:`gs_render_fn` bit for bit."""
    from splatrl.gs.infer import Renderer

    renderer = Renderer(model)

    def render(viewmat, K, width, height, sun_dirs):
        return renderer.render_suns(renderer.camera(viewmat, K, width, height), sun_dirs)["rgb"].cpu()

    return render


def wrong_maps(model, cams, width: int, height: int, gt_depth: np.ndarray, z_range: tuple[float, float],
               span: float, geo_cfg: GeoGridConfig) -> list[np.ndarray]:  # fmt: skip
    """Per camera ``(viewmat, K)`` of ``cams`` the wrong-geometry pixels of the geometric error grid
    (:func:`splatrl.reward.geo.wrong_pixels`): the model's median depth (the mesh stage's depth
    renderer, pixels below the opacity threshold left out, depths binned over ``z_range``) against
    the ground truth's depth ``gt_depth`` [views, H, W] (0 off the target), tolerance
    ``geo_cfg.depth_tol`` × ``span``."""
    from splatrl.recon.tsdf import gs_depth_maps

    vms, Ks = np.stack([c[0] for c in cams]), np.stack([c[1] for c in cams])
    gs_z, gs_a = gs_depth_maps(model, vms, Ks, width, height, "median", geo_cfg.alpha_threshold, z_range,
                               geo_cfg.median_bins)  # fmt: skip
    tol = geo_cfg.depth_tol * span
    return [wrong_pixels(gs_z[i], gs_a[i], gt_depth[i], gt_depth[i] > 0, tol, geo_cfg.alpha_threshold)
            for i in range(len(cams))]  # fmt: skip


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``psnr_grid``: PSNR and reward of ``inputs["gs"]/model.pt`` per Sun context × view direction.

    Reads ``cfg["psnr_grid"]`` (:class:`PSNRGridConfig`); ``inputs``: ``gs`` (folder with
    ``model.pt``), ``target`` (span and radius), ``dataset`` (its ``meta.json`` gives the Sun
    contexts, camera distance, target radius and image size), ``lattice_gt`` (the lattice's ground
    truth, which must be of this grid's views and size).
    Writes ``psnr_grid.csv`` (:data:`GRID_COLUMNS`), ``grid_meta.json`` (the dataset's orbit, which
    the reward model's eclipse gate needs, and the grid's settings), ``metrics.json`` and
    ``timings.json`` (render times); ``geo_grid.csv`` (:data:`splatrl.reward.geo.GEO_COLUMNS`,
    settings ``cfg["geo_grid"]``, :class:`GeoGridConfig`).
    """
    from splatrl.gs.model import MODEL_FILE, GaussianModel
    from splatrl.target import load_target

    t_start = time.perf_counter()
    gcfg = PSNRGridConfig.from_dict(cfg["psnr_grid"])
    geo_cfg = GeoGridConfig.from_dict(cfg["geo_grid"])
    meta = read_meta(inputs["dataset"])
    width, height = lattice_size(cfg["psnr_grid"], meta)
    target = load_target(inputs["target"])
    model = GaussianModel.load(Path(inputs["gs"]) / MODEL_FILE, device="auto")  # CUDA if the job has it
    views, camera = lattice_cameras(meta, gcfg.n_views, width, height)
    t0 = time.perf_counter()
    lattice = LatticeGT(inputs["lattice_gt"])
    lattice.check(lit_contexts(meta), views, width, height)
    read_gt_s = time.perf_counter() - t0
    with raster.render_threads():
        t0 = time.perf_counter()
        # W per view: the GS geometry against the ground truth's depth (no Sun), with the mesh
        # stage's depth renderers (median GS depth, pixels below the opacity threshold left out)
        z_mid, r = float(meta["camera_distance"]), float(target.radius)
        wrong = wrong_maps(model, [camera(v) for v in views], width, height, lattice.depth,
                           (z_mid - r, z_mid + r), float(target.span), geo_cfg)  # fmt: skip
        n_target = int((lattice.depth > 0).sum())
        geo_depth_s = time.perf_counter() - t0
        geo = GeoGrid(wrong, views, geo_cfg.error_low, geo_cfg.error_high)
        table, timing = compute_psnr_grid(
            None, None, camera, meta["sun_contexts"], views, width, height, gcfg.psnr_low_db, gcfg.psnr_high_db,
            progress=True, measure=gcfg.measure, render_pred_suns=gs_render_suns_fn(model),
            ground_truth=lambda ctx, vi: lattice.render(ctx["index"], vi),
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
            "render_gt_s": timing["render_gt_s"],  # reading the stored ground truth of each pair
            "ms_per_pred_render": 1e3 * timing["render_pred_s"] / n,
            "ms_per_gt_render": 1e3 * timing["render_gt_s"] / n,
            "read_lattice_gt_s": read_gt_s,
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
