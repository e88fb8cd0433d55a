"""The record ``docs/results/ppo_equivalence/`` is consistent: its summary is what the current
code computes from its recorded runs, it covers at least five paired seeds per policy kind, and
its runs name the jobs of the config the study states (numpy and sb3 on the same upstream)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
from conftest import load_script
import pytest

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "docs" / "results" / "ppo_equivalence"


def _study():
    return load_script("workflow/scripts/ppo_equivalence.py")


def test_record_summary_is_recomputed_from_its_runs():
    study = _study()
    runs = pd.read_csv(RECORD / "runs.csv")
    assert list(runs.columns) == study.RUN_COLUMNS
    fresh = study.summarise(runs)
    recorded = pd.read_csv(RECORD / "summary.csv")
    assert list(recorded[["kind", "metric"]].itertuples(index=False)) == list(fresh[["kind", "metric"]].itertuples(index=False))
    for col in ("n_seeds", "mean_numpy", "mean_sb3", "diff_mean", "ci_low", "ci_high", "ttest_p", "rel_diff"):
        np.testing.assert_allclose(recorded[col].to_numpy(float), fresh[col].to_numpy(float), rtol=1e-5, atol=1e-12,
                                   err_msg=col)  # fmt: skip
    assert (recorded["ci_includes_0"].astype(bool) == fresh["ci_includes_0"]).all()


def test_record_pairs_five_seeds_per_kind_on_shared_upstream():
    runs = pd.read_csv(RECORD / "runs.csv")
    for kind, sub in runs.groupby("kind"):
        per_impl = {impl: set(g["seed"]) for impl, g in sub.groupby("implementation")}
        assert set(per_impl) == {"numpy", "sb3"}, kind
        assert len(per_impl["numpy"] & per_impl["sb3"]) >= 5, kind
        # each implementation has its own training and rollout job at every seed
        assert sub.groupby("seed")["train_key"].nunique().eq(2).all(), kind
    meta = json.loads((RECORD / "study.json").read_text())
    assert len(meta["commit"]) == 40 and meta["command"].startswith("python workflow/scripts/ppo_equivalence.py")


@pytest.mark.parametrize("kind", ["coverage", "splatrl"])
def test_summary_md_states_what_summary_csv_says(kind):
    """summary.md's verdict columns are summary.csv's, not written by hand."""
    recorded = pd.read_csv(RECORD / "summary.csv")
    lines = {l.split("|")[2].strip(): [c.strip() for c in l.split("|")[1:-1]]
             for l in (RECORD / "summary.md").read_text().splitlines() if l.startswith(f"| {kind} |")}  # fmt: skip
    for r in recorded[recorded["kind"] == kind].itertuples():
        cells = lines[r.metric]
        assert cells[2] == str(r.n_seeds)
        assert cells[7] == ("yes" if r.ci_includes_0 else "**no**")
        if r.metric == "eval_return":
            assert cells[8] == ("yes" if str(r.within_5pct) == "True" else "**no**")
