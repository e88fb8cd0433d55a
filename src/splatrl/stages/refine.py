"""Stage ``refine``: a GS model trained from scratch on the coarse training set plus one or more
capture sets (``captures_1``, ``captures_2``, ..., in that order), with the coarse settings (optimiser,
learning rates, densification schedule, seed, renderer); only the iteration count,
``refine.iterations`` (null: ``gs.iterations``), and the views whose depth maps seed the initial
points, ``refine.init_views`` (``all``: the coarse set and the captures; ``coarse``: the coarse
set only, so the captures supervise by their images alone), are its own, the same for every
refined model.
``variant["name"]`` labels the model (coverage-31, random-31, splatrl-31, splatrl-62).
Outputs: as ``coarse_gs`` (model.pt, point_cloud.ply, train_curve.csv, metrics.json with PSNR
inside/outside the withheld cone, depth_eval.png) and ``timings.json``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from splatrl.core.io import write_timings
from splatrl.core.variants import RefineVariant
from splatrl.gs.config import GSConfig
from splatrl.gs.train import train
from splatrl.render.dataset import concat_views, load_views, read_meta
from splatrl.stages.gs_outputs import write_model_outputs

CAPTURE_ROLE = "captures_"
"""Prefix of the capture-set input roles: ``captures_1``, ``captures_2``, ... (:func:`capture_roles`)."""


def capture_roles(inputs) -> list[str]:
    """The capture-set roles of ``inputs`` in their order (``captures_2`` before ``captures_10``)."""
    roles = [r for r in inputs if r.startswith(CAPTURE_ROLE)]
    bad = [r for r in roles if not r[len(CAPTURE_ROLE):].isdigit()]
    if bad:
        raise KeyError(f"refine: input role(s) {bad} are not captures_<number>")
    return sorted(roles, key=lambda r: int(r[len(CAPTURE_ROLE):]))


def refine_config(cfg: dict) -> GSConfig:
    """The coarse GS settings with the refinement's iteration count."""
    gs = GSConfig.from_dict(cfg["gs"])
    iterations = cfg["refine"]["iterations"]
    return gs if iterations is None else dataclasses.replace(gs, iterations=int(iterations))


INIT_VIEWS = ("all", "coarse")


def init_views_of(cfg: dict, coarse, views):
    """The views whose ground-truth depth maps seed a refined model's initial points:
    ``refine.init_views`` "all" (``views``, the coarse set and the captures) or "coarse"
    (the coarse set only). The coarse set's depth stands for the SfM points a real pipeline
    starts from; a capture's depth is a sensor the chaser does not carry."""
    mode = cfg["refine"]["init_views"]
    if mode not in INIT_VIEWS:
        raise ValueError(f"refine.init_views must be one of {INIT_VIEWS}, got {mode!r}")
    return views if mode == "all" else coarse


def run(cfg: dict, inputs: dict[str, Path], out: Path, scratch: Path | None = None) -> None:
    """Stage refine; ``scratch`` is the job's checkpoint folder (every ``gs.checkpoint_interval``
    iterations; a rerun resumes from it), None for no checkpoints."""
    name = RefineVariant.from_cfg(cfg).name
    gs_cfg = refine_config(cfg)
    seed = int(cfg["seed"])
    dataset = Path(inputs["dataset"])
    coarse = load_views(dataset, "train")
    sets = [load_views(inputs[r], "train") for r in capture_roles(inputs)]
    if not sets:
        raise KeyError(f"refine[{name}] needs input 'captures_1', got {sorted(inputs)}")
    views = concat_views(coarse, *sets)
    init_views = init_views_of(cfg, coarse, views)
    meta = read_meta(dataset)
    t0 = time.perf_counter()
    model, curve = train(views, gs_cfg, seed, progress=True, checkpoint_dir=scratch,
                         init_views=None if init_views is views else init_views)
    train_s = time.perf_counter() - t0
    extra = {"model": name, "iterations": gs_cfg.iterations, "appearance": gs_cfg.appearance, "seed": seed,
             "n_train_views": len(views), "n_captures": int(sum(len(s) for s in sets)),
             "withheld_fraction": meta.get("withheld_fraction"),
             "init_views": cfg["refine"]["init_views"]}  # fmt: skip
    write_model_outputs(model, curve, load_views(dataset, "eval"), Path(out), extra,
                        title=f"{name} ({gs_cfg.iterations} it., {len(views)} views)")
    write_timings(out, {"train_s": train_s})
