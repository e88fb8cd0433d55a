"""The sensitivity study's mechanism number, from geometry alone (no GS model, no policy).

The paper explains Splat-RL's advantage by the coverage rule's sphere model: a waypoint counts as
inspected when the view is within ``view_angle`` and the Sun within ``sun_angle`` of the waypoint's
normal on a sphere, whatever the spacecraft's real shape and shadows. Views that would show the
withheld wing in sunlight but fail that test are views the coverage policy is never paid for.

For one setting (target, orbit, coverage rule, withheld cone) this module takes every lit Sun
context of the orbit (``n_contexts`` true anomalies, eclipse left out) × a Fibonacci lattice of
view directions at the dataset's camera range (inside the inspection radius, so every pair is in
range), ray traces the ground truth at a small image size and records per pair

* ``wing_lit_share``: pixels showing the withheld wing (part ``withheld_part``) in direct sunlight,
  as a share of the target's pixels; the pair *sees the withheld wing lit* when it is at least
  ``wing_lit_min``;
* ``admitted``: the coverage rule (:func:`splatrl.env.coverage.inspected_by`) inspects at least
  one waypoint from this (view, Sun) pair.

The mechanism number is ``P(admitted | sees the withheld wing lit)``: of the pairs that see the
withheld wing lit and in range, the fraction the coverage rule admits. The paper's explanation
predicts that Splat-RL's advantage over coverage grows as it falls. Also reported: the same inside
the withheld cone only (the views the coarse model lacks), ``P(sees the wing lit | admitted)`` (how
many of the admitted pairs are worth taking for the wing) and the share of pairs seeing it lit.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from splatrl.env.config import CoverageConfig
from splatrl.env.coverage import fibonacci_waypoints, inspected_by
from splatrl.orbit.config import OrbitConfig
from splatrl.render.camera import fibonacci_sphere, look_at
from splatrl.render.dataset import sun_contexts
from splatrl.render.raytrace import GroundTruthRenderer

PAIRS_FILE = "pairs.csv"
"""A ``mechanism`` stage folder's pair table (:data:`PAIR_COLUMNS`, :func:`pair_table`)."""
PAIR_COLUMNS = ["context", "true_anomaly", "view", "view_x", "view_y", "view_z", "sun_x", "sun_y", "sun_z",
                "in_cone", "target_px", "wing_lit_share", "wing_lit", "admitted"]  # fmt: skip


def pair_table(target, orbit: OrbitConfig, coverage: CoverageConfig, *, n_contexts: int, n_views: int,
               image_size: int, camera_distance: float, cone_half_angle_deg: float,
               withheld_part: str, wing_lit_min: float, render_cfg: dict,
               threads: int = 0) -> pd.DataFrame:  # fmt: skip
    """One row per (lit Sun context, view direction) with :data:`PAIR_COLUMNS` (see the module).

    ``target``: a :class:`splatrl.target.Target`; the withheld cone is centred on its
    ``wing_axis_vector`` with half angle ``cone_half_angle_deg``. ``withheld_part`` is
    ``metrics.withheld_part``, ``wing_lit_min`` ``sensitivity.mechanism.wing_lit_min`` and
    ``render_cfg`` the ``render`` section.
    """
    if withheld_part not in target.label_names:
        raise ValueError(f"withheld_part {withheld_part!r} is not a part of the target {target.label_names}")
    if not 0.0 < wing_lit_min < 1.0:
        raise ValueError(f"wing_lit_min must be in (0, 1), got {wing_lit_min!r}")
    renderer = GroundTruthRenderer(target, threads=threads, **render_cfg)
    wing_faces = np.flatnonzero(target.face_labels == target.label_names.index(withheld_part))
    views = fibonacci_sphere(int(n_views))
    in_cone = views @ np.asarray(target.wing_axis_vector, float) >= math.cos(math.radians(cone_half_angle_deg))
    waypoints = fibonacci_waypoints(coverage.n_waypoints)
    cams = [look_at(v, camera_distance, target.radius, image_size, image_size) for v in views]
    rows = []
    for ctx in sun_contexts(int(n_contexts), orbit):
        if ctx["eclipse"]:
            continue
        sun = np.asarray(ctx["sun_dir"], float)
        admitted = inspected_by(views, np.broadcast_to(sun, views.shape), waypoints, coverage).any(axis=1)
        for vi, (v, (viewmat, K)) in enumerate(zip(views, cams)):
            o = renderer.render(viewmat, K, image_size, image_size, sun)
            n_target = int(o["mask"].sum())
            wing_lit = int((np.isin(o["face"], wing_faces) & o["lit"]).sum())
            share = wing_lit / n_target if n_target else 0.0
            rows.append((ctx["index"], ctx["true_anomaly"], vi, *v, *sun, bool(in_cone[vi]), n_target, share,
                         share >= wing_lit_min, bool(admitted[vi])))  # fmt: skip
    if not rows:
        raise ValueError(f"every one of the {n_contexts} Sun contexts is in eclipse: no pair to measure")
    return pd.DataFrame(rows, columns=PAIR_COLUMNS)


def _share(num: pd.Series, den: pd.Series) -> float:
    n = int(den.sum())
    return float((num & den).sum() / n) if n else math.nan


def mechanism_numbers(pairs: pd.DataFrame) -> dict:
    """The summary numbers of a :func:`pair_table`: ``mechanism`` = P(admitted | wing lit) over all
    pairs, ``mechanism_in_cone`` the same over view directions inside the withheld cone,
    ``precision`` = P(wing lit | admitted), ``wing_lit_share_of_pairs`` and ``admitted_share``, and
    the pair counts."""
    lit, adm, cone = pairs["wing_lit"].astype(bool), pairs["admitted"].astype(bool), pairs["in_cone"].astype(bool)
    return {
        "mechanism": _share(adm, lit),
        "mechanism_in_cone": _share(adm, lit & cone),
        "precision": _share(lit, adm),
        "wing_lit_share_of_pairs": float(lit.mean()),
        "admitted_share": float(adm.mean()),
        "n_pairs": int(len(pairs)),
        "n_wing_lit": int(lit.sum()),
        "n_wing_lit_in_cone": int((lit & cone).sum()),
        "n_admitted": int(adm.sum()),
        "n_contexts_lit": int(pairs["context"].nunique()),
        "n_views": int(pairs["view"].nunique()),
    }
