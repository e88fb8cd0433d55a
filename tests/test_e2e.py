"""End-to-end: the Snakemake DAG on config/tiny.yaml in a temporary directory."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.e2e


def snakemake(workdir: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    cmd = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(workdir), *args]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1200, cwd=workdir)
    if check and p.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed:\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}")
    return p


def scheduled(p: subprocess.CompletedProcess) -> set[str]:
    """Rule names a dry run would execute."""
    return set(re.findall(r"^rule (\w+):", p.stdout + p.stderr, flags=re.M)) - {"all"}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    wd = tmp_path_factory.mktemp("e2e")
    shutil.copytree(ROOT / "config", wd / "config")
    return wd


def test_bad_config_stops_before_any_job(workdir):
    p = snakemake(workdir, "-n", "all", "--configfile", "config/tiny.yaml", "--config", "seed=-3", check=False)
    assert p.returncode != 0
    assert "'seed'" in p.stdout + p.stderr and "minimum" in p.stdout + p.stderr
    assert not (workdir / "results").exists()


def test_dataset_stage_alone(workdir):
    snakemake(workdir, "--cores", "2", "dataset", "--configfile", "config/tiny.yaml")
    (ds,) = (workdir / "results" / "dataset").iterdir()
    meta = json.loads((ds / "meta.json").read_text())
    assert meta["n_train"] == 60 and meta["n_train_in_cone"] == 0
    assert len(list((ds / "images" / "train").glob("*.png"))) == 60
    assert not (workdir / "results" / "coarse_gs").exists()  # only the stage asked for and its inputs


def test_full_tiny_dag_then_nothing_to_do(workdir):
    dry = snakemake(workdir, "-n", "all", "--configfile", "config/tiny.yaml")
    assert {"coarse_gs_job", "psnr_grid_job", "reward_model_job"} <= scheduled(dry)
    assert "dataset_job" not in scheduled(dry)  # already complete from the previous test
    snakemake(workdir, "--cores", "2", "all", "--configfile", "config/tiny.yaml")
    again = snakemake(workdir, "-n", "all", "--configfile", "config/tiny.yaml")
    assert scheduled(again) == set(), again.stdout
    res = workdir / "results"
    for stage in ("target", "dataset", "coarse_gs", "psnr_grid", "reward_model"):
        (folder,) = (res / stage).iterdir()
        assert json.loads((folder / "stage.json").read_text())["stage"] == stage
    (gs,) = (res / "coarse_gs").iterdir()
    metrics = json.loads((gs / "metrics.json").read_text())
    assert metrics  # the stage measured something
    assert not list(res.glob("*/.tmp-*"))


def test_later_value_reruns_only_downstream(workdir):
    (workdir / "later.yaml").write_text("reward_model:\n  epochs: 7\n")
    dry = snakemake(workdir, "-n", "all", "--configfile", "config/tiny.yaml", "later.yaml")
    assert scheduled(dry) == {"reward_model_job"}
    # Setting the value back finds the old folders: nothing to do.
    back = snakemake(workdir, "-n", "all", "--configfile", "config/tiny.yaml")
    assert scheduled(back) == set()
