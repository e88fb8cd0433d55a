"""The SLURM profile: every rule that runs a job has resources, and a dry run of the seed sweep
through the profile resolves without a cluster (no sbatch is called in a dry run; the dry runs are
slow: Snakemake resolves the whole sweep)."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "workflow" / "profiles" / "slurm"
GPU_RULES = ("coarse_gs_job", "refine_job", "psnr_grid_job", "mesh_job")


def job_rules() -> set[str]:
    """Rules of workflow/rules/*.smk that run a command (shell), by name."""
    names = set()
    for f in (ROOT / "workflow" / "rules").glob("*.smk"):
        for block in re.split(r"^rule ", f.read_text(), flags=re.M)[1:]:
            name, body = block.split(":", 1)
            body = re.split(r"^\S", body, flags=re.M)[0]  # up to the next top-level statement
            if re.search(r"^\s+shell:", body, flags=re.M):
                names.add(name.strip())
    return names


def test_every_job_rule_has_resources_and_gpu_rules_ask_for_one():
    prof = yaml.safe_load((PROFILE / "config.yaml").read_text())
    res = prof["set-resources"]
    rules = job_rules()
    assert {"coarse_gs_job", "sweep_summary_job", "paper"} <= rules
    local = {"sweep", "sensitivity", "completion"}  # localrules in workflow/rules/sweep.smk
    missing = sorted(r for r in rules - local if r not in res)
    assert not missing, f"rules without resources in the SLURM profile: {missing}"
    for r in rules - local:
        assert {"runtime", "mem_mb", "cpus_per_task"} <= set(res[r]), r
        assert ("gres=gpu" in str(res[r].get("slurm_extra", ""))) == (r in GPU_RULES), r
        assert prof["set-threads"][r] == res[r]["cpus_per_task"], r


@pytest.mark.slow
def test_sweep_dry_run_through_the_profile(tmp_path):
    shutil.copytree(ROOT / "config", tmp_path / "config")
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    cmd = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(tmp_path), "-n",
           "--profile", str(PROFILE), "sweep", "--configfile", "config/quick.yaml"]  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out[-4000:]
    assert re.search(r"^sweep_summary_job\s+1$", out, flags=re.M), out[-3000:]
    assert re.search(r"^table1_job\s+5$", out, flags=re.M), out[-3000:]
    assert "slurm_extra=--gres=gpu:1" in out and "runtime=240" in out
    assert not (tmp_path / "results").exists()  # a dry run writes nothing


@pytest.mark.slow
def test_sensitivity_dry_run_through_the_profile(tmp_path):
    """The whole sensitivity study (11 settings x 3 seeds at config/quick.yaml's scale) resolves
    through the profile; jobs that settings share appear once."""
    shutil.copytree(ROOT / "config", tmp_path / "config")
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    cmd = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(tmp_path), "-n",
           "--profile", str(PROFILE), "sensitivity", "--configfile", "config/quick.yaml",
           "config/sensitivity.yaml"]  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out[-4000:]
    n_settings = len(yaml.safe_load((ROOT / "config" / "sensitivity.yaml").read_text())["sensitivity"]["settings"])
    assert re.search(r"^sensitivity_summary_job\s+1$", out, flags=re.M), out[-3000:]
    tables = int(re.search(r"^table1_job\s+(\d+)$", out, flags=re.M).group(1))
    assert tables == 3 * n_settings  # every (setting, seed) has its own Table 1
    mech = int(re.search(r"^mechanism_job\s+(\d+)$", out, flags=re.M).group(1))
    assert 1 < mech < n_settings  # settings with the default geometry share one mechanism job
    datasets = int(re.search(r"^dataset_job\s+(\d+)$", out, flags=re.M).group(1))
    assert datasets < 3 * n_settings  # settings that leave the dataset alone share it
    assert not (tmp_path / "results").exists()
