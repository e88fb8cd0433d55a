"""The workflow through a real SLURM cluster: a single-node cluster started by
``workflow/scripts/slurm_local.sh`` (munged, slurmctld, slurmd), a part of the tiny DAG submitted
job by job with sbatch by Snakemake's SLURM executor (the project's profile, sized for this node),
its outputs compared byte for byte with the local tiny run, and a job made to fail inside SLURM.

The part is the two chains that end in the metrics of Splat-RL-31 and of random-31: 15 jobs, one
or more of every stage rule whose job runs on a compute node except ``table1`` and ``figures``
(every rule is the same generated template, only its resources differ). The whole tiny DAG (47
jobs) costs about 16 minutes through the plugin's polling; ``workflow/scripts/slurm_compare.sh all
config/tiny.yaml`` runs and compares it (docs/cluster.md).

Slow (the local tiny DAG, and the part through the scheduler). Needs SLURM installed
(``slurm_local.sh install``, which ``.ci/run`` runs) and root (it starts the daemons); otherwise it
skips and says why.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from e2e_helpers import new_workdir, snakemake
from splatrl.pipeline import load_config, ordered, plan
from splatrl.record import compared

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "workflow" / "scripts" / "slurm_local.sh"
pytestmark = [pytest.mark.slow, pytest.mark.e2e]
ENDS = ("metrics_splatrl_31", "metrics_random_31")  # the jobs whose chains go through SLURM


def _why_not() -> str | None:
    missing = [c for c in ("slurmctld", "slurmd", "sbatch", "squeue", "munged") if shutil.which(c) is None]
    if missing:
        return (f"SLURM is not installed ({', '.join(missing)} not on PATH): `bash workflow/scripts/slurm_local.sh "
                "install` installs Debian's packages (.ci/run does)")  # fmt: skip
    if os.geteuid() != 0:
        return "starting slurmctld and slurmd needs root"
    return None


def _script(env: dict, *args: str) -> str:
    p = subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, env=env, timeout=180)
    assert p.returncode == 0, f"slurm_local.sh {' '.join(args)} failed:\n{p.stdout}\n{p.stderr}"
    return p.stdout


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A running single-node cluster; yields (environment with SLURM_CONF, profile folder, state folder)."""
    why = _why_not()
    if why:
        pytest.skip(why)
    state = tmp_path_factory.mktemp("slurm")
    env = {**os.environ, "SPLATRL_SLURM_DIR": str(state), "PYTHON": sys.executable}
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    out = _script(env, "start")
    assert "idle" in out
    env["SLURM_CONF"] = str(state / "slurm.conf")
    profile = Path(_script(env, "profile").strip().splitlines()[-1])
    try:
        yield env, profile, state
    finally:
        _script(env, "stop")


def _manifests(results: Path) -> dict[str, dict]:
    """stage/key -> the file manifest (name -> size, SHA-256) of every finished stage folder,
    without what runs are not compared on (TensorBoard's event files: ``splatrl.record.compared``)."""
    out = {}
    for record in results.glob("*/*/stage.json"):
        files = json.loads(record.read_text())["manifest"]
        out[f"{record.parent.parent.name}/{record.parent.name}"] = compared(files)
    return out


def _completed(state: Path) -> list[str]:
    log = state / "log" / "jobcomp.log"
    return [line for line in log.read_text().splitlines() if "JobState=COMPLETED" in line] if log.exists() else []


def _part() -> tuple[list[str], set[str]]:
    """The Snakemake targets of :data:`ENDS` (their folders) and every ``stage/key`` their chains
    hold, from the tiny config's plan."""
    jobs = plan(load_config([ROOT / "config" / "config.yaml", ROOT / "config" / "tiny.yaml"]))
    targets = [jobs[name].path(Path("results")).as_posix() for name in ENDS]
    chain = {f"{j.stage}/{j.key}" for name in ENDS for j in ordered(jobs[name])}
    return targets, chain


@pytest.fixture(scope="module")
def slurm_run(cluster, tmp_path_factory):
    env, profile, state = cluster
    wd = new_workdir(tmp_path_factory, "slurm_tiny")
    targets, chain = _part()
    before = len(_completed(state))
    p = snakemake(wd, "--profile", str(profile), *targets, "--configfile", "config/tiny.yaml", env=env, timeout=2400)
    return wd, p, _completed(state)[before:], targets, chain


def test_a_part_of_the_tiny_dag_runs_through_slurm_and_matches_the_local_run(slurm_run, tiny_run):
    wd, p, completed, _, chain = slurm_run
    via_slurm, here = _manifests(wd / "results"), _manifests(tiny_run / "results")
    assert via_slurm.keys() == chain and len(chain) == 15 and chain <= here.keys()
    stages = {k.split("/")[0] for k in chain}
    assert stages == {"target", "dataset", "coarse_gs", "lattice_gt", "psnr_grid", "reward_model", "train_policy",
                      "rollout", "control", "refine", "mesh", "metrics"}, stages  # fmt: skip
    differ = sorted(k for k in chain if via_slurm[k] != here[k])
    assert not differ, f"stage folders whose files differ between SLURM and local runs: {differ}"
    # one SLURM job per Snakemake job: every stage folder went through sbatch
    assert len(completed) == len(chain), (len(completed), len(chain))
    assert "with SLURM jobid" in p.stdout + p.stderr


def test_a_job_failing_inside_slurm_is_reported_and_leaves_nothing(slurm_run, cluster):
    """metrics' input (the mesh folder) altered in place (same size, other bytes): the pre-run check
    (sizes) passes, the job's own digest check fails inside SLURM. Snakemake names the job's log; no
    folder is left at its key; with the input restored, a rerun completes with the same files."""
    env, profile, _ = cluster
    wd, _, _, targets, _ = slurm_run
    res = wd / "results"
    folder = wd / targets[0]
    record = json.loads((folder / "stage.json").read_text())
    manifest = record["manifest"]
    damaged = res / record["inputs"]["mesh"] / "metrics.json"
    good = damaged.read_bytes()
    shutil.rmtree(folder)
    try:
        damaged.write_bytes(good.replace(b"0", b"1", 1) if b"0" in good else good[::-1])
        assert damaged.stat().st_size == len(good)
        p = snakemake(wd, "--profile", str(profile), *targets, "--configfile", "config/tiny.yaml", env=env, check=False)
        text = p.stdout + p.stderr
        assert p.returncode != 0
        assert f"results/logs/metrics/{folder.name}.log" in text and "Error in rule metrics_job" in text
        assert "SLURM" in text
        assert not folder.exists() and not list((res / "metrics").glob(".tmp-*"))
        log = (res / "logs" / "metrics" / f"{folder.name}.log").read_text()
        assert "metrics.json" in log and record["inputs"]["mesh"] in log  # the job said which file was damaged
    finally:
        damaged.write_bytes(good)
    snakemake(wd, "--profile", str(profile), *targets, "--configfile", "config/tiny.yaml", env=env)
    assert json.loads((folder / "stage.json").read_text())["manifest"] == manifest
