"""``splatrl <stage> [--variant NAME]``: every job of every stage is reachable from the CLI, with
its upstream jobs; a real run of one job of a multi-job stage rebuilds exactly its folder."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from splatrl.cli import select_jobs, stage_jobs
from splatrl.config import ConfigError
from splatrl.pipeline import STAGES, load_config, ordered, plan

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "splatrl.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def default_plan():
    return plan(load_config([ROOT / "config" / "config.yaml"]))


def test_every_job_of_every_multi_job_stage_is_selectable(default_plan):
    multi = {s for s in STAGES if len(stage_jobs(default_plan, s)) > 1}
    assert {"refine", "rollout", "train_policy", "control", "mesh", "metrics", "psnr_grid", "reward_model"} <= multi
    for stage in multi:
        mine = stage_jobs(default_plan, stage)
        # as Snakemake's target of the stage's name: its own-named job, else all of its jobs
        assert select_jobs(default_plan, stage, None) == ([mine[stage]] if stage in mine else list(mine.values()))
        for name, job in mine.items():
            assert select_jobs(default_plan, stage, name) == [job]
            if name != stage:
                short = name[len(stage) + 1:]
                assert select_jobs(default_plan, stage, short) == [job]
                assert select_jobs(default_plan, stage, short.replace("_", "-")) == [job]
    assert select_jobs(default_plan, "psnr_grid", None) == [default_plan["psnr_grid"]]  # the coarse model's
    assert len(select_jobs(default_plan, "refine", None)) == len(stage_jobs(default_plan, "refine")) > 1
    with pytest.raises(ConfigError, match="refine_splatrl_31"):  # the message lists the stage's jobs
        select_jobs(default_plan, "refine", "splatrl_99")


def test_the_cli_lists_a_job_and_its_upstream_jobs(default_plan, capsys, monkeypatch):
    """``-n`` prints the job and every upstream job in dependency order (one line each), for one
    variant of each multi-job stage (``splatrl.cli.main`` in this process, from the repository
    root as the command runs; the slow test below runs the command itself)."""
    from splatrl.cli import main

    monkeypatch.chdir(ROOT)
    for stage, variant in (("refine", "splatrl_62"), ("rollout", "splatrl_2"), ("train_policy", "coverage"),
                           ("control", "oracle"), ("mesh", "gt_floor"), ("metrics", "random_31"),
                           ("psnr_grid", "splatrl_31"), ("reward_model", "splatrl_31")):
        assert main([stage, "--variant", variant, "-n", "--results", "/nonexistent"]) == 0
        out = capsys.readouterr()
        job = default_plan[f"{stage}_{variant}"]
        lines = out.out.strip().splitlines()
        assert [ln.split()[1] for ln in lines] == [j.key for j in ordered(job)]
        assert lines[-1].split()[0] == f"{stage}_{variant}" and all(ln.endswith("[missing]") for ln in lines)
    assert main(["refine", "--variant", "nope", "-n"]) == 2
    assert "refine_coverage_31" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.e2e
def test_one_job_of_a_multi_job_stage_runs_from_the_cli(tiny_run, tmp_path):
    """``splatrl metrics --variant gt_floor`` in a results root holding only its upstream folders
    (copied from the tiny run): it checks them, runs the one missing job, and writes the same files
    as the Snakemake run did."""
    cfg = load_config([ROOT / "config" / "config.yaml", ROOT / "config" / "tiny.yaml"])
    jobs = plan(cfg)
    job = jobs["metrics_gt_floor"]
    results = tmp_path / "results"
    for dep in ordered(job)[:-1]:
        shutil.copytree(dep.path(tiny_run / "results"), dep.path(results))
    p = _cli("metrics", "--variant", "gt_floor", "--configfile", "config/tiny.yaml", "--results", str(results))
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.count("(complete)") == len(ordered(job)) - 1 and "[metrics_gt_floor] running" in p.stdout
    ours = json.loads((job.path(results) / "stage.json").read_text())["manifest"]
    theirs = json.loads((job.path(tiny_run / "results") / "stage.json").read_text())["manifest"]
    assert {k: v for k, v in ours.items() if k != "timings.json"} == {k: v for k, v in theirs.items() if k != "timings.json"}
    assert not [j for j in jobs.values() if j.stage == "metrics" and j is not job and j.path(results).exists()]


def test_a_stage_job_exits_with_its_output_written(tmp_path):
    """``--job`` through the command's entry (which ends a completed job with ``os._exit``): exit
    status 0, the folder printed (stdout to a pipe, so buffered until the flush) and complete; a
    job refused before it starts exits 2 with its message, through the normal exit."""
    from splatrl.core.stagefiles import verify_stage_folder

    spec = _target_spec(tmp_path)
    p = _cli("target", "--job", json.dumps(spec), "--threads", "1")
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == spec["out"]
    verify_stage_folder(Path(spec["out"]))
    bad = _cli("dataset", "--job", json.dumps(spec))
    assert bad.returncode == 2 and "--job is for stage 'target', not 'dataset'" in bad.stderr


def test_stage_imports_leave_the_collector_on(monkeypatch):
    import gc

    from splatrl import cli

    def boom(n):
        raise RuntimeError("no threads")

    monkeypatch.setattr(cli, "_threads", boom)
    with pytest.raises(RuntimeError, match="no threads"):
        cli._imports_without_gc("refine", 1)
    assert gc.isenabled()
    gc.unfreeze()


def _target_spec(tmp_path) -> dict:
    cfg = load_config([ROOT / "config" / "config.yaml", ROOT / "config" / "tiny.yaml"])
    return plan(cfg)["target"].spec(tmp_path / "results")


def test_a_torch_free_stage_runs_without_loading_torch(tmp_path):
    """A job of a stage registered ``torch=False`` (target) through the command loads no torch,
    and the runner fails one that does, before its folder is in place."""
    assert not STAGES["target"].torch and STAGES["refine"].torch
    spec = _target_spec(tmp_path)
    code = ("import sys, json; from splatrl.cli import main; "
            "rc = main(['target', '--job', sys.argv[1], '--threads', '1']); print('torch' in sys.modules); sys.exit(rc)")
    p = subprocess.run([sys.executable, "-c", code, json.dumps(spec)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0 and p.stdout.split()[-1] == "False", p.stdout + p.stderr
    spec = _target_spec(tmp_path / "again")
    code = ("import sys, json; from splatrl.pipeline import run_spec; from splatrl.stages import target; "
            "real = target.run\n"
            "def run(cfg, inputs, out):\n    import torch\n    return real(cfg, inputs, out)\n"
            "target.run = run; run_spec(json.loads(sys.argv[1]))")
    p = subprocess.run([sys.executable, "-c", code, json.dumps(spec)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode != 0 and "stage target is registered torch-free" in p.stderr, p.stderr
    assert not Path(spec["out"]).exists()
