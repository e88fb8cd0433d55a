"""Stage ``psnr_grid``: render a trained GS model and the ground truth over the dataset's Sun
contexts × a Fibonacci lattice of full-sphere view directions; write ``psnr_grid.csv`` (eqs. 9–10)."""

from __future__ import annotations

import functools
import json
import time
from pathlib import Path

import numpy as np

from splatrl.core.io import write_json, write_timings
from splatrl.gs import raster
from splatrl.reward.config import PSNRGridConfig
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
    ``timings.json`` (render times).
    """
    from splatrl.gs.model import GaussianModel
    from splatrl.render import GroundTruthRenderer
    from splatrl.render.camera import fibonacci_sphere, look_at
    from splatrl.target import load_target

    t_start = time.perf_counter()
    gcfg = PSNRGridConfig.from_dict(cfg.get("psnr_grid"))
    meta = json.loads((Path(inputs["dataset"]) / "meta.json").read_text())
    width = gcfg.width or int(meta["width"])
    height = gcfg.height or int(meta["height"])
    gt = GroundTruthRenderer(load_target(inputs["target"]), **(cfg.get("render") or {}))
    model = GaussianModel.load(Path(inputs["gs"]) / "model.pt", device="auto")  # CUDA if the job has it

    def render_gt(viewmat, K, w, h, sun_dir):
        o = gt.render(viewmat, K, w, h, sun_dir)
        return {"rgb": o["rgb"], "mask": o["mask"]}

    camera = functools.partial(
        look_at, distance=float(meta["camera_distance"]), radius=float(meta["target_radius"]), width=width, height=height
    )
    with raster.render_threads():
        table, timing = compute_psnr_grid(
            gs_render_fn(model), render_gt, camera, meta["sun_contexts"], fibonacci_sphere(gcfg.n_views),
            width, height, gcfg.psnr_low_db, gcfg.psnr_high_db, progress=True, measure=gcfg.measure,
        )  # fmt: skip
    out = Path(out)
    table.to_csv(out / GRID_FILE, index=False, float_format="%.9g")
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
        },
    )
    write_json(
        out / "metrics.json",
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
        },
    )
