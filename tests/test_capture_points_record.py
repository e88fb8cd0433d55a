"""The record ``docs/results/capture_points/`` is consistent: its summary is what the current code
computes from its recorded runs, it covers seeds 0-2 for both models under every setting, the
settings share nothing but their upstream (one refine job per seed, model and setting), and the
oracle setting's captures come from exact depth while sfm's are measured against the surface."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
from conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "docs" / "results" / "capture_points"


def _study():
    return load_script("workflow/scripts/capture_points_study.py")


def test_record_summary_is_recomputed_from_its_runs():
    study = _study()
    runs = pd.read_csv(RECORD / "runs.csv")
    assert list(runs.columns) == study.RUN_COLUMNS
    table, md = study.summarise(runs)
    recorded = pd.read_csv(RECORD / "summary.csv")
    assert list(recorded[["model", "capture_points"]].itertuples(index=False)) == \
        list(table[["model", "capture_points"]].itertuples(index=False))
    for col in table.columns[2:]:
        np.testing.assert_allclose(recorded[col].to_numpy(float), table[col].to_numpy(float), rtol=1e-6,
                                   equal_nan=True, err_msg=col)  # fmt: skip
    assert (RECORD / "summary.md").read_text() == md


def test_record_covers_every_setting_model_and_seed():
    study = _study()
    runs = pd.read_csv(RECORD / "runs.csv")
    meta = json.loads((RECORD / "study.json").read_text())
    assert len(meta["commit"]) == 40 and set(meta["seeds"]) >= {0, 1, 2}
    grid = {(r.seed, r.model, r.capture_points) for r in runs.itertuples()}
    assert grid == {(s, m, c) for s in meta["seeds"] for m in study.MODELS for c in study.SETTINGS}
    assert runs["refine_key"].nunique() == len(runs)  # every setting its own refinement
    none = runs[runs["capture_points"] == "none"]
    assert (none["n_capture_points"] == 0).all()
    sfm = runs[runs["capture_points"] == "sfm"]
    assert sfm["n_capture_points"].ge(0).all() and sfm["share_within_tol"].dropna().between(0, 1).all()
    assert runs[runs["capture_points"] == "depth"]["n_capture_points"].gt(0).all()


def test_the_first_pass_is_kept_and_recomputes():
    """The first pass (before points outside the cameras' framing were dropped) stays in the record
    beside the final one: its summary is what the study computes from its runs too."""
    study = _study()
    first = RECORD / "first_pass"
    runs = pd.read_csv(first / "runs.csv")
    assert list(runs.columns) == study.RUN_COLUMNS
    assert (first / "summary.md").read_text() == study.summarise(runs)[1]
    assert json.loads((first / "study.json").read_text())["commit"] != json.loads((RECORD / "study.json").read_text())["commit"]
