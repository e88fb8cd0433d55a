"""The tables of the design (splatrl.design): the plan, Table 1, the figures, the capture sets and
the sweep's comparisons all follow them; a model added as one row, and a policy added as one row
(plus the code of its reward field), reach every one of them."""

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import splatrl
from splatrl.design import (CAPTURE_SOURCES, MODELS, REWARD_FIELDS, Policy, chain, comparisons, figure_roles,
                            reference_comparisons, table1_roles)

ROOT = Path(__file__).resolve().parents[1]
PKG = Path(splatrl.__file__).parent

DUMMY = '''
MODELS["mixed_62"] = Model("mixed_62", "Coverage and random ({images})", "coverage + random, {images} images",
                           ("rollout_coverage", "control_random"), psnr_grid=True, fig8="Mixed ({images})",
                           compare_with=("coverage_31",))
REWARD_FIELDS["psnr_copy"] = RewardField("psnr_copy", suffix="copy")
CAPTURE_SOURCES["rollout_splatrl_copy"] = CaptureSource(
    "rollout_splatrl_copy", "splatrl-copy", Policy("splatrl", reward="psnr_copy"),
    Trajectory("splatrl_copy", "Splat-RL, copied reward", "fig4z_splatrl_copy", "Splat-RL, copied reward",
               color="tab:olive"))
MODELS["splatrl_copy_31"] = Model("splatrl_copy_31", "Splat-RL copied reward ({images})",
                                  "Splat-RL copy, {images} images", ("rollout_splatrl_copy",), psnr_grid=True,
                                  compare_with=("splatrl_31",))
'''
"""A model of two existing capture sets, and a policy on a new reward field (with its model)."""
DUMMY_FIELD_CODE = '''
FIELDS["psnr_copy"] = FIELDS["psnr"]  # the new field's grid: the PSNR grid under another name
'''
"""The new reward field's stage code (:data:`splatrl.stages.reward_model.FIELDS`)."""

PROBE = textwrap.dedent('''
    import json
    from splatrl.pipeline import load_config, plan
    from splatrl.recon.table import ROWS
    from splatrl.stats.seeds import COMPARISONS
    from splatrl.stats.captures import set_of
    from splatrl.stages.figures import GRID_NAMES, GRID_ROLES, MODEL_LABELS, ROLLOUT_ROLES
    from splatrl.stages.table1 import CAPTURE_SETS, GS_ROWS, FIG8_LABELS, model_captures
    jobs = plan(load_config(["config/config.yaml"]))
    name = {id(j): n for n, j in jobs.items()}
    print(json.dumps({
        "jobs": sorted(jobs),
        "inputs": {n: {r: name.get(id(j), "?") for r, j in jobs[n].inputs.items()}
                   for n in ("refine_mixed_62", "reward_model_copy", "train_policy_splatrl_copy",
                             "rollout_splatrl_copy", "refine_splatrl_copy_31")},
        "variants": {n: jobs[n].cfg.get("variant") for n in ("refine_mixed_62", "reward_model_copy",
                                                              "train_policy_splatrl_copy", "rollout_splatrl_copy")},
        "table1_inputs": sorted(jobs["table1"].inputs), "figures_inputs": sorted(jobs["figures"].inputs),
        "rows": list(ROWS), "comparisons": [list(c) for c in COMPARISONS], "grid_names": list(GRID_NAMES),
        "labels": MODEL_LABELS, "gs_rows": GS_ROWS, "fig8": FIG8_LABELS, "grid_roles": GRID_ROLES,
        "rollout_roles": ROLLOUT_ROLES, "capture_sets": CAPTURE_SETS, "set_of": set_of("splatrl_copy_31"),
        "captures": model_captures({"rollout_coverage": (31, 2.0, 31), "rollout_splatrl_1": (31, 1.0, 31),
                                    "rollout_splatrl_2": (29, 0.5, 31), "control_random": (31, 0.0, 31),
                                    "rollout_splatrl_geo": (31, 1.2, 31), "rollout_splatrl_fisher": (31, 0.9, 31),
                                    "control_fisher_greedy": (31, 0.0, 31), "rollout_splatrl_copy": (30, 1.1, 31)}),
    }))
''')


def test_the_table_gives_todays_experiment():
    assert list(MODELS) == ["coarse", "coverage_31", "random_31", "splatrl_31", "splatrl_62", "splatrl_geo_31",
                            "splatrl_fisher_31", "fisher_greedy_31", "gt_floor", "oracle_31"]  # fmt: skip
    assert {("splatrl_geo_31", "coverage_31"), ("splatrl_geo_31", "splatrl_31"), ("splatrl_fisher_31", "splatrl_31"),
            ("splatrl_fisher_31", "coverage_31")} <= set(comparisons())  # fmt: skip
    assert ("fisher_greedy_31", "oracle_31") in reference_comparisons()
    assert "metrics_fisher_greedy_31" in table1_roles() and "control_fisher_greedy" in figure_roles()[1]
    assert comparisons()[0] == ("splatrl_31", "coverage_31")  # the paper's claim is the primary comparison
    assert all(c in CAPTURE_SOURCES for m in MODELS.values() for c in m.captures)
    assert all(b in MODELS for m in MODELS.values() for b in m.compare_with + m.reference_for)
    required, optional = figure_roles()
    assert "psnr_grid_random_31" in optional and "control_random" in optional and "psnr_grid_splatrl_62" in required
    assert "metrics_oracle_31" not in table1_roles() and "metrics_gt_floor" in table1_roles()
    assert chain("rollout_splatrl_2") == ("rollout_splatrl_1", "rollout_splatrl_2")


def test_every_row_names_what_exists():
    """Each capture source's reward field, model and continued source are rows; the reward-model
    stage reads every field; a continuing policy is one iteration later."""
    from splatrl.stages.reward_model import FIELDS

    assert set(FIELDS) == set(REWARD_FIELDS)
    for job, s in CAPTURE_SOURCES.items():
        assert job.startswith("rollout_" if s.is_policy else "control_") and s.make.model in MODELS
        if isinstance(s.make, Policy):
            assert s.make.reward in REWARD_FIELDS
            if s.make.continues:
                assert s.make.iteration == CAPTURE_SOURCES[s.make.continues].make.iteration + 1


def test_the_metric_set_is_the_designs():
    """Table 1's columns, the sweep's metrics and the config's primary_metric all follow METRICS."""
    from splatrl.design import METRICS
    from splatrl.recon.table import COLUMNS
    from splatrl.stats.seeds import LOWER_IS_BETTER

    assert list(LOWER_IS_BETTER) == list(METRICS) and set(METRICS) <= set(COLUMNS)


def test_typed_variants_check_their_fields():
    from splatrl.core.variants import RefineVariant, RolloutVariant, TrainPolicyVariant

    v = TrainPolicyVariant("splatrl", 2, start="continue")
    assert v.as_dict() == {"kind": "splatrl", "iteration": 2, "start": "continue"}
    assert TrainPolicyVariant.from_cfg({"variant": v.as_dict()}) == v
    assert RolloutVariant("splatrl", reward="geometry").as_dict() == {"kind": "splatrl", "iteration": 1,
                                                                      "reward": "geometry"}
    with pytest.raises(ValueError, match="kind"):
        TrainPolicyVariant.from_cfg({"variant": {"kind": "greedy"}})
    with pytest.raises(ValueError, match="unknown variant field"):
        RolloutVariant.from_cfg({"variant": {"kind": "coverage", "strat": "continue"}})
    with pytest.raises(ValueError, match="no variant"):
        RefineVariant.from_cfg({})


def test_refine_takes_any_number_of_capture_sets():
    from splatrl.stages.refine import capture_roles

    assert capture_roles({"dataset": 0, "captures_10": 0, "captures_2": 0, "captures_1": 0}) == [
        "captures_1", "captures_2", "captures_10"]


@pytest.fixture(scope="module")
def dummy_row(tmp_path_factory) -> Path:
    """A copy of the package whose design.py holds the rows of :data:`DUMMY` and whose reward-model
    stage knows the new field (nothing else edited); the folder to put on PYTHONPATH."""
    root = tmp_path_factory.mktemp("dummy_row")
    copy = root / "splatrl"
    shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    for so in PKG.glob("gs/*.so"):  # the compiled rasteriser, if built (not needed to plan)
        shutil.copy2(so, copy / "gs" / so.name)
    (copy / "design.py").write_text((copy / "design.py").read_text() + DUMMY)
    rm = copy / "stages" / "reward_model.py"
    rm.write_text(rm.read_text() + DUMMY_FIELD_CODE)
    return root


def test_a_model_and_a_policy_added_as_rows_reach_every_consumer(dummy_row):
    """The plan, Table 1, the capture-set table, the figures, the sweep's comparisons and the labels
    of a package copy with a model row and a policy row more, read in a fresh interpreter."""
    env = {**os.environ, "PYTHONPATH": str(dummy_row)}
    p = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-3000:]
    got = json.loads(p.stdout)
    # the model of two existing capture sets
    assert {"refine_mixed_62", "mesh_mixed_62", "metrics_mixed_62", "psnr_grid_mixed_62"} <= set(got["jobs"])
    assert got["inputs"]["refine_mixed_62"] == {"dataset": "dataset", "captures_1": "rollout_coverage",
                                                "captures_2": "control_random"}
    assert got["variants"]["refine_mixed_62"] == {"name": "mixed-62"}
    assert {"metrics_mixed_62", "gs_mixed_62"} <= set(got["table1_inputs"]) and "psnr_grid_mixed_62" in got["figures_inputs"]
    assert "mixed_62" in got["rows"] and ["mixed_62", "coverage_31"] in got["comparisons"]
    assert "mixed_62" in got["grid_names"] and got["labels"]["mixed_62"] == "coverage + random, {images} images"
    assert got["gs_rows"]["mixed_62"] == "gs_mixed_62" and got["fig8"]["mixed_62"] == "Mixed ({images})"
    assert got["grid_roles"]["mixed_62"] == "psnr_grid_mixed_62"
    assert got["captures"]["mixed_62"] == [62, 2.0, 62] and got["captures"]["splatrl_62"] == [60, 1.5, 62]
    # the policy on a new reward field: its reward model, training, rollout and model
    assert {"reward_model_copy", "train_policy_splatrl_copy", "rollout_splatrl_copy", "refine_splatrl_copy_31",
            "mesh_splatrl_copy_31", "metrics_splatrl_copy_31", "psnr_grid_splatrl_copy_31"} <= set(got["jobs"])
    assert got["inputs"]["reward_model_copy"] == {"psnr_grid": "psnr_grid"}
    assert got["variants"]["reward_model_copy"] == {"field": "psnr_copy"}
    assert got["inputs"]["train_policy_splatrl_copy"] == {"reward_model": "reward_model_copy"}
    assert got["variants"]["train_policy_splatrl_copy"] == {"kind": "splatrl", "iteration": 1, "reward": "psnr_copy"}
    assert got["inputs"]["rollout_splatrl_copy"] == {"policy": "train_policy_splatrl_copy", "gs": "coarse_gs",
                                                     "reward_model": "reward_model_copy", "target": "target",
                                                     "dataset": "dataset"}
    assert got["variants"]["rollout_splatrl_copy"] == {"kind": "splatrl", "iteration": 1, "reward": "psnr_copy"}
    assert got["inputs"]["refine_splatrl_copy_31"] == {"dataset": "dataset", "captures_1": "rollout_splatrl_copy"}
    assert {"metrics_splatrl_copy_31", "rollout_splatrl_copy"} <= set(got["table1_inputs"])  # Table 1, capture sets
    assert got["capture_sets"]["splatrl-copy"] == "rollout_splatrl_copy" and got["set_of"] == "splatrl-copy"
    assert {"rollout_splatrl_copy", "psnr_grid_splatrl_copy_31"} <= set(got["figures_inputs"])  # the figures
    assert got["rollout_roles"]["splatrl_copy"] == "rollout_splatrl_copy"
    assert ["splatrl_copy_31", "splatrl_31"] in got["comparisons"]  # the sweep
    assert got["captures"]["splatrl_copy_31"] == [30, 1.1, 31]


@pytest.mark.slow
def test_snakemake_schedules_the_added_row_with_no_rule_edited(dummy_row, tmp_path):
    """A dry run of the whole default DAG (slow): Snakemake schedules the row's jobs from the plan."""
    env = {**os.environ, "PYTHONPATH": str(dummy_row)}
    wd = tmp_path / "wd"
    shutil.copytree(ROOT / "config", wd / "config")
    d = subprocess.run([sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(wd), "-n",
                        "--cores", "2", "all"], env=env, capture_output=True, text=True, cwd=wd)  # fmt: skip
    assert d.returncode == 0, (d.stdout + d.stderr)[-3000:]
    out = d.stdout + d.stderr
    assert out.count("rule refine_job:") == 10 and out.count("rule mesh_job:") == 12  # 8 + 2 refinements, 10 + 2 meshes
    assert out.count("rule train_policy_job:") == 6 and out.count("rule reward_model_job:") == 5  # 5 + 1, 4 + 1


def test_the_plans_dag_names_every_job(base_config):
    """``splatrl plan --dot``: one node per job labelled with its job name (which model or policy it
    is, where ``snakemake --dag`` shows only the rule and the key), one edge per input role."""
    from splatrl.pipeline import all_jobs, plan
    from splatrl.pipeline.plan import plan_dot

    jobs = plan(base_config)
    dot = plan_dot(jobs)
    for name, job in jobs.items():
        assert f'[label="{name}\\n{job.key}"]' in dot
    assert dot.count(" -> ") == sum(len(j.inputs) for j in all_jobs(jobs).values())
