"""Why an episode stopped capturing: the capture opportunities left after its last capture.

A rollout that ends short of its budget (``event`` ``time_limit``) flew on after its last
successful capture without finding another valid, novel view. :func:`capture_opportunities`
says why, from the rollout's own files: at every decision state after the last capture (where a
capture is requested or could be), which of the env's conditions (eq. 15 and novelty) failed,
with the env's own tests (:meth:`splatrl.env.inspection.InspectionEnv.capture_conditions`) and
its novelty angle against every capture of the episode (and the earlier iteration's, for the
second). In an unforced Hill–Clohessy–Wiltshire relative orbit the view direction repeats once
per orbit, phase-locked to the true anomaly and so to the eclipse: if every novel direction on
the orbit the chaser keeps falls in eclipse, no number of extra orbits brings a capture, only a
manoeuvre does (``novel_in_range_eclipsed`` = 1 says exactly that).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

DECISION_COLUMNS = ("time_s", "true_anomaly", "x", "y", "z")
"""Columns of a rollout's ``decisions.csv`` this analysis reads (one row per decision state)."""


def capture_opportunities(env, decisions: pd.DataFrame, captures: pd.DataFrame,
                          prior_views: np.ndarray | None = None) -> dict:
    """The decision states of ``decisions`` after the last row of ``captures`` (a rollout's
    ``captures.csv``, with ``time_s`` and ``view_x/y/z``), and of those the fractions that were
    out of range, in eclipse, not novel (within ``env.cfg.novelty_deg`` of a capture or of
    ``prior_views`` [P, 3]), and the count where every condition held (``open``: a capture
    requested there would have succeeded). ``novel_in_range_eclipsed``: of the novel in-range
    states, the fraction in eclipse (None when there is none). ``env`` supplies the config.
    Orbits count from the tables' time origin (a rollout's files: the first rollout's start)."""
    missing = [c for c in DECISION_COLUMNS if c not in decisions.columns]
    if missing:
        raise KeyError(f"capture_opportunities: decisions lack column(s) {missing}")
    period = 2 * math.pi / env.n
    t_last = float(captures["time_s"].max()) if len(captures) else -math.inf
    after = decisions[decisions["time_s"].to_numpy() > t_last]
    out = {
        "last_capture_orbit": (t_last / period) if len(captures) else None,
        "end_orbit": float(decisions["time_s"].max()) / period if len(decisions) else None,
        "states_after_last_capture": int(len(after)),
    }
    if not len(after):
        return {**out, "out_of_range": None, "eclipse": None, "not_novel": None, "open": 0,
                "novel_in_range_eclipsed": None}  # fmt: skip
    pos = after[["x", "y", "z"]].to_numpy(float)
    cond = env.capture_conditions(pos, after["true_anomaly"].to_numpy(float))
    views = [captures[["view_x", "view_y", "view_z"]].to_numpy(float)] if len(captures) else [np.zeros((0, 3))]
    if prior_views is not None and len(prior_views):
        views.append(np.asarray(prior_views, dtype=float).reshape(-1, 3))
    taken = np.concatenate(views)
    r = np.linalg.norm(pos, axis=1, keepdims=True)
    dirs = pos / np.where(r > 0, r, 1.0)
    cos_novel = math.cos(math.radians(env.cfg.novelty_deg))
    novel = (dirs @ taken.T).max(axis=1) <= cos_novel if len(taken) else np.ones(len(pos), bool)
    lit_ok = cond["in_range"] & ~cond["eclipse"]
    candidates = novel & cond["in_range"]
    return {
        **out,
        "out_of_range": float(np.mean(~cond["in_range"])),
        "eclipse": float(np.mean(cond["eclipse"])),
        "not_novel": float(np.mean(~novel)),
        "open": int(np.sum(lit_ok & novel)),
        "novel_in_range_eclipsed": float(np.mean(cond["eclipse"][candidates])) if candidates.any() else None,
    }
