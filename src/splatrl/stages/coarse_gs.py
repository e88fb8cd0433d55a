"""Stage ``coarse_gs``: train the coarse Gaussian model on the dataset's training views and measure
it on the evaluation views (PSNR overall, inside and outside the withheld cone).

Outputs: model.pt, point_cloud.ply (standard 3DGS), train_curve.csv, metrics.json, depth_eval.png
(GT vs GS images and depth maps of evaluation views inside and outside the cone), timings.json
(training and stage seconds, the curve's elapsed times).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch

from splatrl.core.io import write_timings
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.gs.config import GSConfig
from splatrl.gs.train import train
from splatrl.render.dataset import load_views, read_meta
from splatrl.stages.gs_outputs import write_model_outputs


def run(cfg: dict, inputs: dict[str, Path], out: Path, scratch: Path | None = None) -> None:
    """Stage coarse_gs. Reads ``cfg["gs"]`` (:class:`GSConfig`) and ``cfg["seed"]`` (int);
    ``inputs["dataset"]`` is the dataset folder (``inputs["target"]`` is not needed: the dataset's
    images carry everything). ``scratch``: the job's checkpoint folder (every
    ``gs.checkpoint_interval`` iterations; a rerun resumes from it), None for no checkpoints."""
    t_start = time.perf_counter()
    gs_cfg = GSConfig.from_dict(cfg["gs"])
    seed = cfg["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"config key 'seed' must be an integer, got {seed!r}")
    if "dataset" not in inputs:
        raise KeyError(f"coarse_gs needs inputs['dataset'], got inputs {sorted(inputs)}")
    dataset = Path(inputs["dataset"])
    train_views, eval_views = load_views(dataset, "train"), load_views(dataset, "eval")
    meta = read_meta(dataset)
    t0 = time.perf_counter()
    model, curve = train(train_views, gs_cfg, seed, progress=True, checkpoint_dir=scratch)
    train_s = time.perf_counter() - t0
    extra = {
        "iterations": gs_cfg.iterations, "appearance": gs_cfg.appearance, "seed": seed,
        "n_train_views": len(train_views), "withheld_fraction": meta.get("withheld_fraction"),
        "raster_threads": gs_cfg.threads or torch.get_num_threads(),
    }
    metrics = write_model_outputs(model, curve, eval_views, out, extra,
                                  title=f"coarse GS ({gs_cfg.iterations} it., withheld {meta.get('withheld_fraction', 0):.2f})")
    write_timings(out, {"train_time_s": train_s, "wall_time_s": time.perf_counter() - t_start})
    (Path(out) / METRICS_FILE).write_text(json.dumps(metrics, indent=2))
