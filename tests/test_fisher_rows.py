"""The information-gain rows (issue: FisherRF's EIG as a reward and as a greedy reference): the
``fisher_grid`` stage, the ``fisher`` reward model, ``splatrl-fisher`` and ``fisher-greedy`` in
the plan, and what the tiny run made of them."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from splatrl.design import CAPTURE_SOURCES, REWARD_FIELDS
from splatrl.pipeline.plan import load_config, plan

ROOT = Path(__file__).resolve().parents[1]


def test_the_plan_derives_the_fisher_jobs_from_the_rows():
    jobs = plan(load_config([ROOT / "config" / "config.yaml"]))
    grid = jobs["fisher_grid"]
    assert set(grid.inputs) == {"gs", "dataset", "lattice_gt"} and grid.inputs["gs"] is jobs["coarse_gs"]
    assert set(jobs["reward_model_fisher"].inputs) == {"fisher_grid"}
    assert jobs["reward_model_fisher"].cfg["variant"] == {"field": "fisher"}
    assert jobs["train_policy_splatrl_fisher"].inputs["reward_model"] is jobs["reward_model_fisher"]
    greedy = jobs["control_fisher_greedy"]
    assert greedy.inputs["fisher_grid"] is grid and greedy.cfg["variant"] == {"kind": "fisher_greedy"}
    assert "psnr_grid" not in greedy.inputs and "fisher_grid" not in jobs["control_oracle"].inputs
    assert set(jobs["refine_fisher_greedy_31"].inputs) == {"dataset", "captures_1"}
    # the grid reads the lattice and its own section only: a PSNR band change leaves it alone
    other = plan(load_config([ROOT / "config" / "config.yaml"], {"psnr_grid": {"psnr_low_db": 19.0}}))
    assert other["fisher_grid"].key == grid.key and other["psnr_grid"].key != jobs["psnr_grid"].key
    assert other["control_fisher_greedy"].key == greedy.key
    assert REWARD_FIELDS["fisher"].stage == "fisher_grid"
    assert CAPTURE_SOURCES["control_fisher_greedy"].make.grid == "fisher_grid"


def test_stages_name_the_missing_grid(tmp_path):
    from splatrl.stages import control, reward_model

    cfg = load_config([ROOT / "config" / "config.yaml"])
    with pytest.raises(KeyError, match="fisher_grid"):
        control.run({**cfg, "variant": {"kind": "fisher_greedy"}}, {"gs": tmp_path, "target": tmp_path,
                                                                       "dataset": tmp_path}, tmp_path)  # fmt: skip
    with pytest.raises(KeyError, match="fisher_grid"):
        reward_model.run({**cfg, "variant": {"field": "fisher"}}, {"psnr_grid": tmp_path}, tmp_path)


def _folder(run: Path, stage: str, field: str, value) -> Path:
    for f in sorted((run / "results" / stage).iterdir()):
        if f.is_dir() and json.loads((f / "stage.json").read_text())["cfg"].get("variant", {}).get(field) == value:
            return f
    raise AssertionError(f"no {stage} folder with variant {field}={value!r}")


@pytest.mark.slow
@pytest.mark.e2e
def test_fisher_greedy_takes_the_grid_best_first_and_gains_never_grow(tiny_run):
    """FisherRF's greedy on the tiny run: its first pick is the grid's largest lit EIG (H starts
    at H_train, the grid's own denominator), and each later pick's gain is at most the one before
    (H only grows and the candidates only shrink)."""
    grid_dir = next(p for p in (tiny_run / "results" / "fisher_grid").iterdir() if p.is_dir())
    grid = pd.read_csv(grid_dir / "fisher_grid.csv")
    lit = grid[~grid["eclipse"].astype(bool)]
    assert lit["eig"].gt(0).all() and grid[grid["eclipse"].astype(bool)]["reward"].eq(0).all()
    greedy = _folder(tiny_run, "control", "kind", "fisher_greedy")
    m = json.loads((greedy / "metrics.json").read_text())
    gains = np.asarray(m["eig_gain"])
    assert gains[0] == pytest.approx(lit["eig"].max(), rel=1e-6)
    assert np.all(np.diff(gains) <= 1e-6 * gains[0])
    assert m["delta_v_used"] == 0.0 and "upper reference" in m["label"]
    fit = json.loads((_folder(tiny_run, "reward_model", "field", "fisher") / "fit_report.json").read_text())
    assert fit["field"] == "fisher" and np.isfinite(fit["scores"]["sun_mlp/val"]["r2"])


@pytest.mark.slow
@pytest.mark.e2e
def test_fisher_greedy_camera_cache_changes_nothing(tiny_run, monkeypatch):
    """The lattice cameras FisherGreedy keeps between evaluations (least recently used out, within
    CAMERA_CACHE_BYTES) give the picks and gains of the control stage's run, as does a cache of
    one camera (a budget of 0 bytes)."""
    from splatrl.rl import controls

    folder = _folder(tiny_run, "control", "kind", "fisher_greedy")
    stage = json.loads((folder / "stage.json").read_text())
    res, cfg = tiny_run / "results", stage["cfg"]
    want = json.loads((folder / "metrics.json").read_text())["eig_gain"]
    n, novelty = len(want), float(cfg["env"]["novelty_deg"])
    for budget in (controls.CAMERA_CACHE_BYTES, 0):
        monkeypatch.setattr(controls, "CAMERA_CACHE_BYTES", budget)
        greedy = controls.FisherGreedy(res / stage["inputs"]["fisher_grid"], res / stage["inputs"]["gs"],
                                       res / stage["inputs"]["dataset"])  # fmt: skip
        got = greedy.select(n, novelty)
        assert [float(g) for g in got["eig_gain"]] == want
        assert greedy._cam_bytes == sum(b for _, b in greedy._cam.values())
        assert len(greedy._cam) == 1 if budget == 0 else len(greedy._cam) > 1
