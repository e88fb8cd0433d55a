"""The records ``docs/results/ppo_equivalence/`` (numpy against sb3) and
``docs/results/ppo_equivalence_c/`` (c against sb3) are consistent: each summary is what the current
code computes from its recorded runs, each covers at least five paired seeds per policy kind, and
its runs name the jobs of the config the study states (the candidate and sb3 on the same upstream).
The default config's ``ppo.implementation`` has a record that passes: every interval includes 0
and each mean return is within 5 % of SB3's."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
from conftest import load_script
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _study():
    return load_script("workflow/scripts/ppo_equivalence.py")


RECORDS = _study().RECORDS


@pytest.mark.parametrize("cand", sorted(RECORDS))
def test_record_summary_is_recomputed_from_its_runs(cand):
    record = RECORDS[cand]
    study = _study()
    runs = pd.read_csv(record / "runs.csv")
    assert list(runs.columns) == study.RUN_COLUMNS
    fresh = study.summarise(runs)
    recorded = pd.read_csv(record / "summary.csv")
    assert list(recorded[["kind", "metric"]].itertuples(index=False)) == list(fresh[["kind", "metric"]].itertuples(index=False))
    assert study.candidate_of(runs) == cand
    for col in ("n_seeds", f"mean_{cand}", "mean_sb3", "diff_mean", "ci_low", "ci_high", "ttest_p", "rel_diff"):
        np.testing.assert_allclose(recorded[col].to_numpy(float), fresh[col].to_numpy(float), rtol=1e-5, atol=1e-12,
                                   err_msg=col)  # fmt: skip
    assert (recorded["ci_includes_0"].astype(bool) == fresh["ci_includes_0"]).all()


@pytest.mark.parametrize("cand", sorted(RECORDS))
def test_record_pairs_five_seeds_per_kind_on_shared_upstream(cand):
    record = RECORDS[cand]
    runs = pd.read_csv(record / "runs.csv")
    for kind, sub in runs.groupby("kind"):
        per_impl = {impl: set(g["seed"]) for impl, g in sub.groupby("implementation")}
        assert set(per_impl) == {cand, "sb3"}, kind
        assert len(per_impl[cand] & per_impl["sb3"]) >= 5, kind
        # each implementation has its own training and rollout job at every seed
        assert sub.groupby("seed")["train_key"].nunique().eq(2).all(), kind
    meta = json.loads((record / "study.json").read_text())
    assert len(meta["commit"]) == 40 and meta["command"].startswith("python workflow/scripts/ppo_equivalence.py")


@pytest.mark.parametrize("cand", sorted(RECORDS))
@pytest.mark.parametrize("kind", ["coverage", "splatrl"])
def test_summary_md_states_what_summary_csv_says(kind, cand):
    """summary.md's verdict columns are summary.csv's, not written by hand."""
    record = RECORDS[cand]
    recorded = pd.read_csv(record / "summary.csv")
    lines = {l.split("|")[2].strip(): [c.strip() for c in l.split("|")[1:-1]]
             for l in (record / "summary.md").read_text().splitlines() if l.startswith(f"| {kind} |")}  # fmt: skip
    for r in recorded[recorded["kind"] == kind].itertuples():
        cells = lines[r.metric]
        assert cells[2] == str(r.n_seeds)
        assert cells[7] == ("yes" if r.ci_includes_0 else "**no**")
        if r.metric == "eval_return":
            assert cells[8] == ("yes" if str(r.within_5pct) == "True" else "**no**")


def test_the_default_ppo_path_has_a_passing_equivalence_record():
    """``config/config.yaml``'s ``ppo.implementation`` is sb3 itself or a candidate whose record
    passes: every interval includes 0 and each mean return is within 5 % of stock SB3's."""
    from splatrl.pipeline import load_config

    impl = load_config([ROOT / "config" / "config.yaml"])["ppo"]["implementation"]
    if impl == "sb3":
        return
    assert impl in RECORDS, f"ppo.implementation {impl!r} has no equivalence record"
    s = pd.read_csv(RECORDS[impl] / "summary.csv")
    assert s["ci_includes_0"].astype(bool).all(), s[~s["ci_includes_0"].astype(bool)]
    ret = s[s["metric"] == "eval_return"]
    assert len(ret) == 2 and (ret["within_5pct"].astype(str) == "True").all(), ret
