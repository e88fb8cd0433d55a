"""The iteration-2 completion study's summary (stage completion_summary) on synthetic run folders,
and the rollout's completion-phase actions."""

import json

import numpy as np
import pandas as pd
import pytest

from splatrl.stages import completion_summary as cs


def _run(tmp_path, seed, ulp, n1, n2, model_bytes):
    roles = {}
    for role, doc in (("gs", {"psnr_in_cone": 30.0 + ulp, "psnr_out_cone": 35.0}),
                      ("rollout1", {"n_captures": n1, "budget": 31, "event": "budget", "duration_orbits": 2.0}),
                      ("rollout2", {"n_captures": n2, "budget": 31, "event": "budget" if n2 == 31 else "time_limit",
                                    "n_forced": 3, "duration_orbits": 4.5})):  # fmt: skip
        folder = tmp_path / cs.run_role(role, seed, ulp)
        folder.mkdir()
        (folder / "metrics.json").write_text(json.dumps(doc))
        roles[cs.run_role(role, seed, ulp)] = folder
    (roles[cs.run_role("gs", seed, ulp)] / "model.pt").write_bytes(model_bytes)
    return roles


def test_completion_table_counts_runs_and_names_the_short_ones(tmp_path):
    inputs = {**_run(tmp_path, 0, 1, 31, 31, b"a"), **_run(tmp_path, 0, -1, 31, 27, b"b"),
              **_run(tmp_path, 4, 1, 31, 31, b"c"), **_run(tmp_path, 4, -1, 31, 31, b"d")}
    out = tmp_path / "out"
    out.mkdir()
    cs.run({"completion": {"seeds": [0, 4], "perturb_ulp": [1, -1]}}, inputs, out)
    table = pd.read_csv(out / "completion.csv")
    assert list(zip(table["seed"], table["perturb_ulp"])) == [(0, -1), (0, 1), (4, -1), (4, 1)]
    assert table["captures_total"].tolist() == [58, 62, 62, 62] and table["complete"].tolist() == [False, True, True, True]
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["runs"] == 4 and doc["complete"] == 3
    md = (out / "completion.md").read_text()
    assert md.startswith("# Iteration-2 completion: 3 of 4 runs reached 62 images")
    assert "Short of the budget: seed 0 ulp -1 (58 of 62)" in md and "identical coarse models" not in md


def test_completion_summary_rejects_unknown_roles_and_incomplete_runs(tmp_path):
    inputs = _run(tmp_path, 0, 1, 31, 31, b"a")
    with pytest.raises(ValueError, match="'table1_seed0' is not"):
        cs.completion_table({**inputs, "table1_seed0": tmp_path})
    del inputs["rollout2_seed0_ulpp1"]
    with pytest.raises(KeyError, match="rollout2_seed0_ulpp1"):
        cs.completion_table(inputs)


class _Policy:
    """predict() returning the mean [0.5]*5 or, when sampling, a draw from torch's generator."""

    def predict(self, obs, deterministic=True):
        import torch

        return (np.full(5, 0.5) if deterministic else torch.rand(5).numpy()), None


class _Clock:
    time_s = 0.0


def test_completion_actions_are_the_mean_until_the_limit_then_sampled_when_asked():
    import torch

    from splatrl.stages.rollout import _policy_with_completion_rule

    clock = _Clock()
    for sampled in (False, True):
        act = _policy_with_completion_rule(_Policy(), clock, 100.0, sampled)
        clock.time_s = 50.0
        np.testing.assert_array_equal(act(None), np.full(5, 0.5))  # before the limit: the mean, no capture forced
        clock.time_s = 150.0
        torch.manual_seed(0)
        a, b = act(None), act(None)
        assert a[4] == 1.0 and b[4] == 1.0  # capture forced after the limit
        assert (not np.array_equal(a[:4], b[:4])) == sampled  # sampled: the policy's own draws


def test_the_recorded_completion_study_matches_its_rows():
    """docs/results/oracle_depth/completion: the committed summary is what this code makes of the committed
    rows (a record that drifts from the code fails here), and the rows are self-consistent."""
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "docs" / "results" / "oracle_depth" / "completion"
    table = cs.read_completion_record(folder)
    assert (folder / cs.RECORD_SUMMARY).read_text() == cs.completion_markdown(table)
    assert (table["captures_total"] == table["captures_1"] + table["captures_2"]).all()
    assert (table["complete"] == (table["captures_total"] >= table["budget_total"])).all()
    assert not table.duplicated(["seed", "perturb_ulp"]).any()
    # each seed's perturbations are different models (the perturbation changed the bytes)
    assert (table.groupby("seed")["coarse_model_sha256"].nunique() == table.groupby("seed").size()).all()
