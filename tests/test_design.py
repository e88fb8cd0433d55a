"""The one table of models (splatrl.design): the plan, Table 1, the figures, the capture sets and
the sweep's comparisons all follow it, and a model added as one row reaches every one of them."""

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import splatrl
from splatrl.design import CAPTURE_SOURCES, MODELS, comparisons, figure_roles, table1_roles

ROOT = Path(__file__).resolve().parents[1]
PKG = Path(splatrl.__file__).parent

DUMMY = '''
MODELS["mixed_62"] = Model("mixed_62", "Coverage and random (62)", "coverage + random, 62 images",
                           ("rollout_coverage", "control_random"), psnr_grid=True, fig8="Mixed (62)",
                           compare_with=("coverage_31",))
'''

PROBE = textwrap.dedent('''
    import json
    from splatrl.pipeline import load_config, plan
    from splatrl.recon.table import ROWS
    from splatrl.stats.seeds import COMPARISONS
    from splatrl.stages.figures import GRID_NAMES, MODEL_LABELS
    from splatrl.stages.table1 import GS_ROWS, FIG8_LABELS, model_captures
    from splatrl.stages.figures import GRID_ROLES
    jobs = plan(load_config(["config/config.yaml"]))
    name = {id(j): n for n, j in jobs.items()}
    print(json.dumps({
        "jobs": sorted(jobs),
        "refine_inputs": {r: name[id(j)] for r, j in jobs["refine_mixed_62"].inputs.items()},
        "refine_variant": jobs["refine_mixed_62"].cfg["variant"],
        "table1_inputs": sorted(jobs["table1"].inputs), "figures_inputs": sorted(jobs["figures"].inputs),
        "rows": list(ROWS), "comparisons": [list(c) for c in COMPARISONS], "grid_names": list(GRID_NAMES),
        "labels": MODEL_LABELS, "gs_rows": GS_ROWS, "fig8": FIG8_LABELS, "grid_roles": GRID_ROLES,
        "captures": model_captures({"rollout_coverage": (31, 2.0, 31), "rollout_splatrl_1": (31, 1.0, 31),
                                    "rollout_splatrl_2": (29, 0.5, 31), "control_random": (31, 0.0, 31),
                                    "rollout_splatrl_geo": (31, 1.2, 31)}),
    }))
''')


def test_the_table_gives_todays_experiment():
    assert list(MODELS) == ["coarse", "coverage_31", "random_31", "splatrl_31", "splatrl_62", "splatrl_geo_31",
                            "gt_floor", "oracle_31"]  # fmt: skip
    assert {("splatrl_geo_31", "coverage_31"), ("splatrl_geo_31", "splatrl_31")} <= set(comparisons())
    assert comparisons()[0] == ("splatrl_31", "coverage_31")  # the paper's claim is the primary comparison
    assert all(c in CAPTURE_SOURCES for m in MODELS.values() for c in m.captures)
    assert all(b in MODELS for m in MODELS.values() for b in m.compare_with + m.reference_for)
    required, optional = figure_roles()
    assert "psnr_grid_random_31" in optional and "control_random" in optional and "psnr_grid_splatrl_62" in required
    assert "metrics_oracle_31" not in table1_roles() and "metrics_gt_floor" in table1_roles()


@pytest.fixture(scope="module")
def dummy_row(tmp_path_factory) -> Path:
    """A copy of the package whose design.py holds one more row (and nothing else edited); the
    folder to put on PYTHONPATH."""
    root = tmp_path_factory.mktemp("dummy_row")
    copy = root / "splatrl"
    shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "design.py").write_text((copy / "design.py").read_text() + DUMMY)
    return root


@pytest.mark.slow
def test_a_model_added_as_one_row_reaches_every_consumer(dummy_row):
    """The plan, Table 1, the figures, the sweep's comparisons and the labels of a package copy with
    one more row, read in a fresh interpreter (slow: it imports the copy and plans from scratch)."""
    env = {**os.environ, "PYTHONPATH": str(dummy_row)}
    p = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-3000:]
    got = json.loads(p.stdout)
    assert {"refine_mixed_62", "mesh_mixed_62", "metrics_mixed_62", "psnr_grid_mixed_62"} <= set(got["jobs"])
    assert got["refine_inputs"] == {"dataset": "dataset", "captures_1": "rollout_coverage", "captures_2": "control_random"}
    assert got["refine_variant"] == {"name": "mixed-62"}
    assert {"metrics_mixed_62", "gs_mixed_62"} <= set(got["table1_inputs"]) and "psnr_grid_mixed_62" in got["figures_inputs"]
    assert got["rows"][-1] == "mixed_62" and ["mixed_62", "coverage_31"] in got["comparisons"]
    assert "mixed_62" in got["grid_names"] and got["labels"]["mixed_62"] == "coverage + random, 62 images"
    assert got["gs_rows"]["mixed_62"] == "gs_mixed_62" and got["fig8"]["mixed_62"] == "Mixed (62)"
    assert got["grid_roles"]["mixed_62"] == "psnr_grid_mixed_62"
    assert got["captures"]["mixed_62"] == [62, 2.0, 62] and got["captures"]["splatrl_62"] == [60, 1.5, 62]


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
    assert out.count("rule refine_job:") == 7 and out.count("rule mesh_job:") == 9  # 6 + 1 refinements, 8 + 1 meshes
