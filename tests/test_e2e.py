"""End-to-end: the Snakemake DAG on config/tiny.yaml in a temporary directory.

The whole tiny DAG runs once per session (the ``tiny_run`` fixture of conftest.py); every test
reads it or dry-runs against it, so the tests run alone, in any order, or with ``-k``.
"""

import json
from pathlib import Path

import pandas as pd
import pytest
import yaml
from PIL import Image
from conftest import assert_figure
from e2e_helpers import new_workdir, scheduled, snakemake

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.slow, pytest.mark.e2e]
TINY = yaml.safe_load((ROOT / "config" / "tiny.yaml").read_text())
BUDGET = TINY["env"]["budget"]


def only_folder(parent: Path) -> Path:
    folders = [p for p in parent.iterdir() if p.is_dir()]
    assert len(folders) == 1, folders
    return folders[0]


def test_bad_config_stops_before_any_job(tmp_path_factory):
    wd = new_workdir(tmp_path_factory, "bad")
    p = snakemake(wd, "-n", "all", "--configfile", "config/tiny.yaml", "--config", "seed=-3", check=False)
    assert p.returncode != 0
    assert "'seed'" in p.stdout + p.stderr and "minimum" in p.stdout + p.stderr
    assert not (wd / "results").exists()


def test_dataset_stage_alone_builds_only_what_it_needs(tmp_path_factory):
    wd = new_workdir(tmp_path_factory, "dataset")
    snakemake(wd, "--cores", "2", "dataset", "--configfile", "config/tiny.yaml")
    ds = only_folder(wd / "results" / "dataset")
    meta = json.loads((ds / "meta.json").read_text())
    assert meta["n_train"] == TINY["dataset"]["n_train"] and meta["n_train_in_cone"] == 0
    assert len(list((ds / "images" / "train").glob("*.png"))) == TINY["dataset"]["n_train"]
    assert sorted(p.name for p in (wd / "results").iterdir() if p.name not in ("logs", "benchmarks")) == ["dataset", "target"]


def test_complete_tree_schedules_nothing(tiny_run):
    again = snakemake(tiny_run, "-n", "all", "--configfile", "config/tiny.yaml")
    assert scheduled(again) == {}, again.stdout[-3000:]
    assert not list((tiny_run / "results").glob("*/.tmp-*"))


def test_every_planned_job_completed_once(tiny_run):
    res = tiny_run / "results"
    expect = {"target": 1, "dataset": 1, "coarse_gs": 1, "lattice_gt": 1, "psnr_grid": 5, "fisher_grid": 1,
              "reward_model": 4, "train_policy": 5, "rollout": 5, "control": 3, "refine": 8, "mesh": 10, "metrics": 10,
              "table1": 1, "figures": 1}  # fmt: skip
    for stage, n in expect.items():
        folders = [p for p in (res / stage).iterdir() if p.is_dir()]
        assert len(folders) == n, (stage, folders)
        for f in folders:
            assert json.loads((f / "stage.json").read_text())["stage"] == stage


def test_rollouts_hold_the_budget_of_real_captures(tiny_run):
    for folder in [*(tiny_run / "results" / "rollout").iterdir(), *(tiny_run / "results" / "control").iterdir()]:
        caps = pd.read_csv(folder / "captures.csv")
        assert len(caps) == BUDGET
        size = (TINY["dataset"]["width"], TINY["dataset"]["height"])
        for p in caps["image"]:  # each capture an RGB image of the dataset's size
            with Image.open(folder / p) as img:
                assert (img.mode, img.size) == ("RGB", size), (folder / p, img.mode, img.size)
        frames = json.loads((folder / "transforms_train.json").read_text())["frames"]
        assert len(frames) == BUDGET
        assert caps["psnr_pre"].between(5, 101).all() and caps["lit_fraction"].between(0, 1).all()


def test_table1_has_every_row_and_column(tiny_run):
    paper = tiny_run / "results" / "paper"
    table = pd.read_csv(paper / "table1.csv")
    assert len(table) == 9
    for col in ("chamfer", "hd95", "hd", "fscore"):
        assert col in table.columns and table[col].notna().all(), col
    captures = dict(zip(table["row"], table["captures"]))
    assert captures["coarse"] == 0 and captures["splatrl_62"] == 2 * BUDGET and captures["splatrl_geo_31"] == BUDGET
    assert captures["splatrl_fisher_31"] == BUDGET and captures["fisher_greedy_31"] == BUDGET
    assert (paper / "table1.md").read_text().count("\n|") >= 10
    sets = pd.read_csv(paper / "capture_sets.csv")
    assert {"splatrl-geo", "splatrl-fisher", "fisher-greedy (reference)"} <= set(sets["set"])
    for fig in ("fig3_coverage", "fig4_splatrl_1", "fig4b_splatrl_geo", "fig4c_splatrl_fisher", "fig5_splatrl_2",
                "fig6_illumination", "fig7_psnr_change", "fig8_depth"):
        assert_figure(paper / f"{fig}.png", 600, 400, pdf=True)


def test_a_late_value_reruns_only_what_reads_it(tiny_run):
    (tiny_run / "later.yaml").write_text("metrics:\n  fscore_threshold: 0.03\n")
    dry = snakemake(tiny_run, "-n", "all", "--configfile", "config/tiny.yaml", "later.yaml")
    assert scheduled(dry) == {"metrics_job": 10, "table1_job": 1, "paper": 1}
    back = snakemake(tiny_run, "-n", "all", "--configfile", "config/tiny.yaml")  # set back: nothing to do
    assert scheduled(back) == {}


def test_iteration2_completes_its_budget_under_both_float_perturbations(tmp_path_factory):
    """The tiny experiment's second Splat-RL iteration, once per float-level perturbation of the
    models (gs.init_perturb_ulp +1 and -1: different model bytes, as another machine's floats give),
    reaches its budget: 2 x 8 captures in each run, on the default PPO path (c)."""
    wd = new_workdir(tmp_path_factory, "completion")
    # the default PPO path (config/tiny.yaml keeps numpy for the main tiny run): c end to end
    (wd / "completion.yaml").write_text("completion:\n  seeds: [0]\n  perturb_ulp: [1, -1]\nppo:\n  implementation: c\n")
    snakemake(wd, "--cores", "2", "completion", "--configfile", "config/tiny.yaml", "completion.yaml")
    table = pd.read_csv(wd / "results" / "completion" / "completion.csv")
    assert sorted(table["perturb_ulp"]) == [-1, 1]
    assert table["coarse_model_sha256"].nunique() == 2  # the perturbations changed the models' bytes
    assert (table["captures_1"] == BUDGET).all() and (table["captures_2"] == BUDGET).all(), table.to_string()
    assert table["complete"].all()
