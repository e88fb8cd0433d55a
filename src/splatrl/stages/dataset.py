"""Stage ``dataset``: ray-traced training images (withheld cone) and the fixed evaluation set."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from splatrl.orbit import OrbitConfig
from splatrl.render.dataset import META_FILE, DatasetConfig, write_split, build_frames, cone_half_angle
from splatrl.render.raytrace import GroundTruthRenderer
from splatrl.target import load_target


def run(cfg: dict, inputs: dict, out: Path) -> None:
    """Stage ``dataset``: render training/evaluation images of ``inputs["target"]`` into ``out``."""
    dcfg = DatasetConfig.from_dict(cfg["dataset"])
    ocfg = OrbitConfig.from_dict(cfg["orbit"])
    target = load_target(inputs["target"])
    renderer = GroundTruthRenderer(target, **cfg["render"])
    axis = target.wing_axis_vector / np.linalg.norm(target.wing_axis_vector)
    contexts, train, evals = build_frames(dcfg, ocfg, target.radius, axis, int(cfg["seed"]))
    out = Path(out)
    write_split(out, "train", train, renderer, dcfg)
    write_split(out, "eval", evals, renderer, dcfg)
    meta = {
        "config": dataclasses.asdict(dcfg),
        "orbit": dataclasses.asdict(ocfg),
        "seed": int(cfg["seed"]),
        "cone_axis": axis.tolist(),
        "cone_half_angle_deg": math.degrees(cone_half_angle(dcfg.withheld_fraction)),
        "withheld_fraction": dcfg.withheld_fraction,
        "sun_contexts": contexts,
        "target_radius": target.radius,
        "target_span": target.span,
        "camera_distance": dcfg.camera_distance_m,
        "width": dcfg.width,
        "height": dcfg.height,
        "n_train": len(train),
        "n_eval": len(evals),
        "n_eval_in_cone": int(sum(f["in_cone"] for f in evals)),
        "n_train_in_cone": int(sum(f["in_cone"] for f in train)),
    }
    (out / META_FILE).write_text(json.dumps(meta, indent=2))
    from splatrl.plots.dataset import plot_contact_sheet, plot_orbit_contexts

    plot_orbit_contexts(meta, out / "fig2_orbit_contexts.png")
    plot_contact_sheet(out, out / "contact_sheet_train.png", split="train")
