"""Stage ``mechanism``: the geometry-only mechanism number of one sensitivity setting
(:mod:`splatrl.stats.mechanism`): of the (view, Sun) pairs that see the withheld wing lit and in
range, the fraction the coverage rule admits. Writes ``pairs.csv`` (one row per pair),
``mechanism.json`` (the numbers and the settings they were computed with) and ``timings.json``."""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

from splatrl.core.io import write_json, write_timings
from splatrl.core.stagefiles import MECHANISM_FILE
from splatrl.env.config import CoverageConfig
from splatrl.orbit.config import OrbitConfig
from splatrl.render.dataset import DatasetConfig, cone_half_angle
from splatrl.stats.config import MechanismConfig
from splatrl.stats.mechanism import PAIRS_FILE, mechanism_numbers, pair_table
from splatrl.target import load_target


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``mechanism``. Reads ``dataset`` (camera range, withheld fraction), ``orbit`` (Sun
    path, beta angle), ``coverage`` (the rule), ``render``, ``metrics.withheld_part`` and
    ``sensitivity.mechanism`` (:class:`MechanismConfig`); ``inputs["target"]``: the setting's target."""
    t0 = time.perf_counter()
    mcfg = MechanismConfig(**cfg["sensitivity"]["mechanism"])
    dcfg = DatasetConfig.from_dict(cfg["dataset"])
    half = math.degrees(cone_half_angle(dcfg.withheld_fraction))
    pairs = pair_table(
        load_target(inputs["target"]), OrbitConfig.from_dict(cfg["orbit"]), CoverageConfig.from_dict(cfg["coverage"]),
        n_contexts=mcfg.n_contexts, n_views=mcfg.n_views, image_size=mcfg.image_size,
        camera_distance=dcfg.camera_distance_m, cone_half_angle_deg=half,
        withheld_part=cfg["metrics"]["withheld_part"], wing_lit_min=mcfg.wing_lit_min,
        render_cfg=cfg["render"],
    )  # fmt: skip
    out = Path(out)
    pairs.to_csv(out / PAIRS_FILE, index=False, float_format="%.7g")
    numbers = mechanism_numbers(pairs)
    write_json(out / MECHANISM_FILE, {**numbers, "cone_half_angle_deg": half, "settings": dataclasses.asdict(mcfg),
                                      "coverage": cfg["coverage"], "orbit": cfg["orbit"]})  # fmt: skip
    write_timings(out, {"total_s": time.perf_counter() - t0, "n_pairs": numbers["n_pairs"]})
