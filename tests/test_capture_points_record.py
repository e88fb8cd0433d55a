"""The records of the capture-points study are consistent: ``docs/results/capture_points/`` (seeds
0-2, measured before the default was chosen) and ``docs/results/capture_points_interaction/`` (the
init × policy interaction at the sweep's seeds, recorded seed by seed). Each summary and interaction
table is what the current code computes from its recorded runs, each covers its seeds for both
models under every setting, the settings share nothing but their upstream (one refine job per seed,
model and setting), and the oracle setting's captures come from exact depth while sfm's are
measured against the surface."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "docs" / "results" / "capture_points"
INTERACTION = ROOT / "docs" / "results" / "capture_points_interaction"
RECORDS = [RECORD, *([INTERACTION] if (INTERACTION / "runs.csv").is_file() else [])]


def _study():
    return load_script("workflow/scripts/capture_points_study.py")


@pytest.mark.parametrize("record", RECORDS, ids=[p.name for p in RECORDS])
def test_record_summary_is_recomputed_from_its_runs(record):
    study = _study()
    runs = pd.read_csv(record / "runs.csv")
    assert list(runs.columns) == study.RUN_COLUMNS
    table, md = study.summarise(runs)
    recorded = pd.read_csv(record / "summary.csv")
    assert list(recorded[["model", "capture_points"]].itertuples(index=False)) == \
        list(table[["model", "capture_points"]].itertuples(index=False))
    for col in table.columns[2:]:
        np.testing.assert_allclose(recorded[col].to_numpy(float), table[col].to_numpy(float), rtol=1e-6,
                                   equal_nan=True, err_msg=col)  # fmt: skip
    assert (record / "summary.md").read_text() == md
    inter, recorded = study.interaction(runs), pd.read_csv(record / "interaction.csv")
    assert list(recorded[["metric", "quantity"]].itertuples(index=False)) == \
        list(inter[["metric", "quantity"]].itertuples(index=False))
    for col in ("n", "mean", "ci_low", "ci_high", "ttest_p", "wilcoxon_p", "positive"):
        np.testing.assert_allclose(recorded[col].to_numpy(float), inter[col].to_numpy(float), rtol=1e-6,
                                   equal_nan=True, err_msg=col)  # fmt: skip


def test_the_interaction_contrasts_are_differences_of_the_advantages():
    """On made-up runs: the advantage is coverage − Splat-RL (Splat-RL − coverage for wing
    completeness), and each contrast the seed-wise difference of two settings' advantages."""
    study = _study()
    rows = []
    for seed in range(4):
        for i, (k, shift) in enumerate(zip(study.SETTINGS, (0.0, 0.002, -0.001))):
            cov = 0.012 + shift + 0.001 * seed + 0.0001 * seed * i
            for model, c in (("coverage_31", cov), ("splatrl_31", 0.011 + 0.0005 * seed)):
                rows.append({"seed": seed, "model": model, "capture_points": k, "chamfer": c, "hd95": 4 * c,
                             "wing_completeness": 0.5 + (0.1 + 0.01 * seed if model == "splatrl_31" else 0.0)})  # fmt: skip
    t = study.interaction(pd.DataFrame(rows)).set_index(["metric", "quantity"])
    assert study.SETTINGS == ("sfm", "depth", "none")
    assert t.loc[("chamfer", "advantage sfm"), "mean"] == pytest.approx(0.001 + 0.0005 * 1.5)
    assert t.loc[("chamfer", "advantage depth − advantage sfm"), "mean"] == pytest.approx(0.002 + 0.0001 * 1.5)
    assert t.loc[("chamfer", "advantage depth − advantage none"), "mean"] == pytest.approx(0.003 - 0.0001 * 1.5)
    assert t.loc[("chamfer", "advantage none − advantage sfm"), "positive"] == 0
    assert t.loc[("wing_completeness", "advantage none"), "mean"] == pytest.approx(0.115)
    assert (t["n"] == 4).all()



def test_collect_keeps_the_seeds_already_recorded(tmp_path):
    """A record resumed on a machine whose results/ holds only the new seeds: the rows of the seeds
    recorded before stay byte for byte, a recollected seed replaces its rows, and the rows keep the
    collect order (seed, then setting, then model); a runs.csv of other columns is refused."""
    study = _study()
    rows = [{c: None for c in study.RUN_COLUMNS} | {"seed": seed, "model": m, "capture_points": k,
            "n_capture_points": 100 + seed, "chamfer": 0.0123456789 + seed * 1e-4, "refine_key": f"r{seed}{m}{k}"}
            for seed in (0, 1) for k in study.SETTINGS for m in study.MODELS]  # fmt: skip
    path = tmp_path / "runs.csv"
    pd.DataFrame(rows, columns=study.RUN_COLUMNS).to_csv(path, index=False, float_format="%.9g")
    before = path.read_text()
    new = pd.DataFrame([r | {"seed": 2} for r in rows[:6]][::-1], columns=study.RUN_COLUMNS)
    runs, seeds = study.merge_runs(path, new, [2])
    assert seeds == [0, 1, 2]
    assert list(zip(runs["seed"], runs["capture_points"], runs["model"]))[12:] == \
        [(2, k, m) for k in study.SETTINGS for m in study.MODELS]
    text = runs.to_csv(index=False, float_format="%.9g")
    assert text.startswith(before) and text.count("\n") == 19
    again, seeds = study.merge_runs(path, pd.read_csv(path)[lambda d: d["seed"] == 1].assign(chamfer=0.5), [1])
    assert seeds == [0, 1] and (again[again["seed"] == 1]["chamfer"] == 0.5).all() and len(again) == 12
    pd.DataFrame({"seed": [0]}).to_csv(path, index=False)
    with pytest.raises(SystemExit, match="columns"):
        study.merge_runs(path, new, [2])

@pytest.mark.parametrize("record", RECORDS, ids=[p.name for p in RECORDS])
def test_record_covers_every_setting_model_and_seed(record):
    study = _study()
    runs = pd.read_csv(record / "runs.csv")
    meta = json.loads((record / "study.json").read_text())
    # the seeds-0-2 study is whole; the interaction is recorded seed by seed as the sweep runs
    assert len(meta["commit"]) == 40 and len(meta["seeds"]) >= (3 if record == RECORD else 1)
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
