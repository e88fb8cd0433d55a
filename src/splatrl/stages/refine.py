"""Stage ``refine``: a GS model trained from scratch on the coarse training set plus one or more
capture sets (``captures_1``, ``captures_2``, ..., in that order), with the coarse settings (optimiser,
learning rates, densification schedule, seed, renderer); only the iteration count,
``refine.iterations`` (null: ``gs.iterations``), and what the captures add to the initial points,
``refine.capture_points``, are its own, the same for every refined model. The initial points are
the coarse set's (``gs.init_points`` sampled from its depth maps: the prior model's stand-in) plus,
by ``refine.capture_points`` (:mod:`splatrl.gs.sfm`):

* ``sfm`` (default): the points COLMAP triangulates from the captured images at their known poses
  (settings ``refine.sfm``), written to ``sfm_points.ply`` with ``sfm.json``;
* ``depth``: the captures' ground-truth depth maps, sampled with the coarse set's (an oracle: a
  depth sensor the chaser does not carry);
* ``none``: nothing (the captures supervise by their images alone).

``variant["name"]`` labels the model (coverage-31, random-31, splatrl-31, splatrl-62).
Outputs: as ``coarse_gs`` (model.pt, point_cloud.ply, train_curve.csv, metrics.json with PSNR
inside/outside the withheld cone and the initial cloud's counts, depth_eval.png), ``timings.json``,
and with ``sfm`` the cloud and its report.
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


def capture_points_mode(cfg: dict) -> str:
    """``refine.capture_points`` (:data:`splatrl.gs.sfm.CAPTURE_POINT_MODES`), checked."""
    from splatrl.gs.sfm import CAPTURE_POINT_MODES

    mode = cfg["refine"]["capture_points"]
    if mode not in CAPTURE_POINT_MODES:
        raise ValueError(f"refine.capture_points must be one of {CAPTURE_POINT_MODES}, got {mode!r}")
    return mode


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
    mode = capture_points_mode(cfg)
    meta = read_meta(dataset)
    out = Path(out)
    timings, points = {}, None
    if mode == "sfm":
        from splatrl.gs.sfm import ImageSet, SfMConfig, capture_points, write_points

        t0 = time.perf_counter()
        sfm = capture_points(ImageSet.of_split(dataset, coarse),
                             [ImageSet.of_split(inputs[r], v) for r, v in zip(capture_roles(inputs), sets)],
                             SfMConfig.from_dict(cfg["refine"]["sfm"]))  # fmt: skip
        write_points(out, sfm)
        timings["sfm_s"] = time.perf_counter() - t0
        timings["sfm_steps_s"] = sfm.report["seconds"]
        points = (sfm.points, sfm.colors, sfm.dirs)
    t0 = time.perf_counter()
    model, curve = train(views, gs_cfg, seed, progress=True, checkpoint_dir=scratch,
                         init_views=None if mode == "depth" else coarse, extra_points=points)  # fmt: skip
    timings["train_s"] = time.perf_counter() - t0
    # the captures' points: counted (sfm, none), or for depth their expected number among the
    # gs.init_points sampled uniformly from every foreground depth pixel
    cap_px = sum(int((v.depths > 0).sum()) for v in sets)
    share = cap_px / max(cap_px + int((coarse.depths > 0).sum()), 1)
    n_capture_points = {"sfm": 0 if points is None else len(points[0]), "none": 0,
                        "depth": share * min(gs_cfg.init_points, cap_px + int((coarse.depths > 0).sum()))}[mode]
    extra = {"model": name, "iterations": gs_cfg.iterations, "appearance": gs_cfg.appearance, "seed": seed,
             "n_train_views": len(views), "n_captures": int(sum(len(s) for s in sets)),
             "withheld_fraction": meta.get("withheld_fraction"), "capture_points": mode,
             "n_capture_points": n_capture_points, "capture_depth_pixel_share": share}  # fmt: skip
    write_model_outputs(model, curve, load_views(dataset, "eval"), out, extra,
                        title=f"{name} ({gs_cfg.iterations} it., {len(views)} views)")
    write_timings(out, timings)
