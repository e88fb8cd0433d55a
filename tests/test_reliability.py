"""Reliability: recovery after kills, stale temporary folders, racing runners, stage manifests,
loaders that name damaged files and their stage, numerical guards (docs/reliability.md)."""

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from splatrl.config import deep_update
from splatrl.core.guards import NonFiniteError, check_finite, check_step
from splatrl.core.stagefiles import (
    MissingStageFileError,
    StageFileError,
    stage_file_error,
    stage_folder,
    stage_state,
    verify_stage_folder,
)
from splatrl.pipeline import clean_stale_tmp, plan, run_spec

from process_helpers import SAFETY_S, tail, tmp_owner, wait_for_exit, wait_until

ROOT = Path(__file__).resolve().parents[1]
SPLATRL = str(Path(sys.executable).parent / "splatrl")
# A dataset big enough to be caught mid-stage (several seconds of rendering on 2 cores).
SLOW_DATASET = ["--configfile", "config/tiny.yaml", "--set", "dataset.n_train=400", "--set", "dataset.width=64",
                "--set", "dataset.height=64"]


def _dead_pid() -> int:
    """The PID of a process that has exited (and been reaped)."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.fixture
def target_job(tmp_path, base_config):
    """A finished target stage folder under tmp_path/results (and its job)."""
    job = plan(base_config)["target"]
    run_spec(job.spec(tmp_path / "results"))
    return job, job.path(tmp_path / "results")


# -- recovery ----------------------------------------------------------------------------------------
# The kill tests wait on events (the job's temporary folder holding images, a process ending), never
# on a guessed duration: process_helpers.SAFETY_S only stops a hung test.


def _start_dataset(results: Path, log: Path) -> subprocess.Popen:
    with open(log, "wb") as f:  # a file, not a pipe nobody reads (a full pipe would stall the job)
        return subprocess.Popen([SPLATRL, "dataset", *SLOW_DATASET, "--results", str(results)], cwd=ROOT,
                                stdout=f, stderr=subprocess.STDOUT)


def _rendering_tmp(results: Path) -> Path | None:
    """The dataset job's temporary folder once it holds 3 training images (of 400), else None."""
    for tmp in (results / "dataset").glob(".tmp-*"):
        if len(list((tmp / "images" / "train").glob("*.png"))) >= 3:
            return tmp
    return None


def _wait_for_rendering(results: Path, proc: subprocess.Popen, log: Path) -> Path:
    """The dataset job's temporary folder, as soon as it holds a few training images."""
    return wait_until(lambda: _rendering_tmp(results), "the dataset job's temporary folder with 3 images", proc, log)


@pytest.mark.slow
def test_sigkill_mid_stage_then_rerun_recovers(tmp_path):
    """SIGKILL during ``splatrl dataset``: no folder at the key, the temporary folder stays; the
    same command run again removes it, finishes the stage and the folder verifies."""
    results, log = tmp_path / "results", tmp_path / "dataset.log"
    proc = _start_dataset(results, log)
    tmp = _wait_for_rendering(results, proc, log)
    assert tmp_owner(tmp) == proc.pid
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(timeout=SAFETY_S) == -signal.SIGKILL
    keys = [d for d in (results / "dataset").iterdir() if not d.name.startswith(".")]
    assert keys == [] and tmp.exists()  # killed: nothing marked complete, the partial folder left
    rerun = subprocess.run([SPLATRL, "dataset", *SLOW_DATASET, "--results", str(results)], cwd=ROOT,
                           capture_output=True, text=True, timeout=SAFETY_S)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert not tmp.exists() and not list((results / "dataset").glob(".tmp-*"))
    (folder,) = [d for d in (results / "dataset").iterdir()]
    doc = verify_stage_folder(folder)
    assert doc["stage"] == "dataset" and len(list((folder / "images" / "train").glob("*.png"))) == 400
    state = subprocess.run([SPLATRL, "plan", *SLOW_DATASET, "--results", str(results)], cwd=ROOT,
                           capture_output=True, text=True, timeout=SAFETY_S)
    assert f"{folder}  [complete]" in state.stdout


@pytest.mark.slow
def test_sigterm_mid_stage_removes_its_temporary_folder(tmp_path):
    """SIGTERM (what Snakemake sends its jobs on Ctrl-C) cleans up like a failure."""
    results, log = tmp_path / "results", tmp_path / "dataset.log"
    proc = _start_dataset(results, log)
    tmp = _wait_for_rendering(results, proc, log)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=SAFETY_S) == 128 + signal.SIGTERM, tail(log)  # SystemExit(128 + SIGTERM)
    assert not tmp.exists() and list((results / "dataset").iterdir()) == []


def test_stale_temporary_folders_of_dead_jobs_are_removed(tmp_path):
    host = socket.gethostname()
    key = "0123456789ab"
    dead = tmp_path / f".tmp-{key}-{host}-{_dead_pid()}"
    old_style = tmp_path / f".tmp-{key}-{_dead_pid()}"  # name of earlier versions
    alive = tmp_path / f".tmp-{key}-{host}-{os.getppid()}"  # a running process's job
    other_host = tmp_path / f".tmp-{key}-another-host-{_dead_pid()}"  # shared file system
    for d in (dead, old_style, alive, other_host):
        (d / "images").mkdir(parents=True)
    removed = clean_stale_tmp(tmp_path)
    assert set(removed) == {dead, old_style}
    assert not dead.exists() and not old_style.exists() and alive.exists() and other_host.exists()


@pytest.mark.slow
def test_snakemake_unlock_works_without_cores(tmp_path):
    """``snakemake --unlock`` (what Snakemake's lock message suggests) needs no --cores."""
    shutil.copytree(ROOT / "config", tmp_path / "config")
    env = dict(os.environ, PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    p = subprocess.run([sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(tmp_path),
                        "--unlock"], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=SAFETY_S)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Unlocked" in p.stdout + p.stderr


@pytest.mark.slow
def test_snakemake_dry_run_stops_on_a_cross_field_rule(tmp_path):
    shutil.copytree(ROOT / "config", tmp_path / "config")
    (tmp_path / "bad.yaml").write_text("gs:\n  densify_from: 3000\n  densify_until: 2000\n")
    env = dict(os.environ, PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    p = subprocess.run([sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(tmp_path),
                        "-n", "all", "--configfile", "bad.yaml"], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=SAFETY_S)
    assert p.returncode != 0
    assert "config key 'gs.densify_from'" in p.stdout + p.stderr and "gs.densify_until" in p.stdout + p.stderr
    assert not (tmp_path / "results").exists()


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM"])
def test_snakemake_killed_mid_stage_then_documented_recovery(tmp_path, sig):
    """Snakemake and its job killed mid-stage. SIGKILL: the rerun stops on Snakemake's lock and the
    README's recovery (``snakemake --unlock && snakemake ...``) finishes the stage, removing the
    partial folder. SIGTERM: Snakemake unlocks itself and the job removes its folder; a plain
    rerun finishes."""
    shutil.copytree(ROOT / "config", tmp_path / "config")
    env = dict(os.environ, PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    sm = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(tmp_path)]
    (tmp_path / "slow.yaml").write_text("dataset: {n_train: 400, width: 64, height: 64}\n")  # caught mid-stage
    run = [*sm, "--cores", "2", "dataset", "--configfile", "config/tiny.yaml", "slow.yaml"]
    log = tmp_path / "snakemake.log"
    with open(log, "wb") as f:
        proc = subprocess.Popen(run, cwd=tmp_path, env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
    tmp = _wait_for_rendering(tmp_path / "results", proc, log)
    os.killpg(proc.pid, getattr(signal, sig))  # Snakemake and the job it runs
    proc.wait(timeout=SAFETY_S)
    wait_for_exit(tmp_owner(tmp), "the dataset job")  # the job's own end (after its SIGTERM cleanup)
    if sig == "SIGKILL":
        assert tmp.exists()
        locked = subprocess.run(run, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=SAFETY_S)
        assert locked.returncode != 0 and "--unlock" in locked.stdout + locked.stderr
        unlock = subprocess.run([*sm, "--unlock"], cwd=tmp_path, env=env, capture_output=True, text=True,
                                timeout=SAFETY_S)
        assert unlock.returncode == 0, unlock.stdout + unlock.stderr
    else:
        assert not tmp.exists(), tail(log)
    again = subprocess.run(run, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=SAFETY_S)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    (folder,) = list((tmp_path / "results" / "dataset").iterdir())
    assert not tmp.exists() and verify_stage_folder(folder)["stage"] == "dataset"


@pytest.mark.slow
def test_snakemake_stops_on_an_empty_folder_at_a_key(tmp_path, base_config):
    """An empty folder at a planned key does not count as done: the dry run names it."""
    shutil.copytree(ROOT / "config", tmp_path / "config")
    folder = plan(base_config)["dataset"].path(tmp_path / "results")
    folder.mkdir(parents=True)
    env = dict(os.environ, PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    p = subprocess.run([sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(tmp_path),
                        "-n", "all"], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=SAFETY_S)
    assert p.returncode != 0
    assert f"rm -r results/dataset/{folder.name}    # corrupt: stage.json" in p.stdout + p.stderr


def test_second_runner_of_a_job_returns_the_first_ones_folder(tmp_path, base_config, monkeypatch):
    """Two runners of one job: the one that finishes second drops its folder instead of failing
    on the rename (Directory not empty)."""
    import splatrl.stages.target as tgt

    job = plan(base_config)["target"]
    spec = job.spec(tmp_path)
    real = tgt.run

    def slow_twin(cfg, inputs, out):
        real(cfg, inputs, out)
        # Meanwhile another runner finishes the same key.
        other = Path(spec["out"]).parent / ".tmp-other"
        other.mkdir()
        real(cfg, inputs, other)
        (other / "stage.json").write_text(json.dumps({"stage": "target", "manifest": {}}))
        os.replace(other, spec["out"])

    monkeypatch.setattr(tgt, "run", slow_twin)
    out = run_spec(spec)
    assert out == Path(spec["out"]) and verify_stage_folder(out)["stage"] == "target"
    assert not list(out.parent.glob(".tmp-*"))


# -- stage folders: manifest, verification, plan states -----------------------------------------------


def test_stage_json_records_a_manifest_and_relative_inputs(target_job, tmp_path, base_config):
    job, folder = target_job
    doc = json.loads((folder / "stage.json").read_text())
    files = {p.relative_to(folder).as_posix(): p for p in folder.rglob("*") if p.is_file()}
    # every file but the record itself and the timings, each with its size and digest
    assert set(doc["manifest"]) == set(files) - {"stage.json", "timings.json"}
    assert {"target.json", "mesh.ply", "faces.npz"} <= set(doc["manifest"])
    for name, m in doc["manifest"].items():
        data = files[name].read_bytes()
        assert m == {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}, name
    timings = json.loads((folder / "timings.json").read_text())
    assert 0 < timings["stage_cpu_s"] <= timings["stage_wall_s"] * (os.cpu_count() or 1) + 0.1
    ds = plan(base_config)["dataset"]
    assert ds.spec(tmp_path / "results")["inputs"]["target"] == str(folder)
    assert "wall_s" not in doc  # timings live in timings.json


def test_empty_folder_at_a_key_is_not_complete(tmp_path, base_config, capsys):
    from splatrl.cli import main

    job = plan(base_config)["target"]
    job.path(tmp_path).mkdir(parents=True)
    assert stage_state(job.path(tmp_path)) == "corrupt: stage.json"
    with pytest.raises(StageFileError, match="incomplete"):
        run_spec(job.spec(tmp_path))
    assert main(["plan", "--base", str(ROOT / "config" / "config.yaml"), "--results", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert f"{job.path(tmp_path)}  [corrupt: stage.json]" in out and "[missing]" in out


def test_altered_or_truncated_file_is_detected(target_job, tmp_path, base_config):
    job, folder = target_job
    assert stage_state(folder) == "complete"
    (folder / "target.json").write_text((folder / "target.json").read_text().replace("1", "2", 1))
    assert stage_state(folder) == "corrupt: target.json"
    with open(folder / "faces.npz", "r+b") as f:
        f.truncate(100)
    with pytest.raises(StageFileError, match=r"faces\.npz.*bytes"):
        verify_stage_folder(folder)
    # A downstream job refuses the damaged input and names the file and its stage.
    ds = plan(base_config)["dataset"]
    with pytest.raises(StageFileError, match=r"output of stage 'target'"):
        run_spec(ds.spec(tmp_path / "results"))
    assert not ds.path(tmp_path / "results").exists()


def test_removed_file_is_detected(target_job):
    _, folder = target_job
    (folder / "mesh.glb").unlink()
    assert stage_state(folder) == "corrupt: mesh.glb"


# -- loaders name the damaged file and its stage -------------------------------------------------------


def _truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def test_stage_file_error_names_file_stage_and_recovery(tmp_path):
    folder = tmp_path / "results" / "psnr_grid" / "0123456789ab"
    folder.mkdir(parents=True)
    (folder / "psnr_grid.csv").write_text("x")
    e = stage_file_error(folder / "psnr_grid.csv", "a PSNR-grid table", ValueError("bad"))
    msg = str(e)
    assert str(folder / "psnr_grid.csv") in msg and "a PSNR-grid table" in msg and "stage 'psnr_grid'" in msg
    assert f"rm -r {folder}" in msg and "ValueError: bad" in msg
    assert isinstance(stage_file_error(folder / "nope.csv", "x"), MissingStageFileError)
    assert isinstance(stage_file_error(folder / "nope.csv", "x"), FileNotFoundError)
    assert stage_folder(folder / "sub" / "f.png") == ("psnr_grid", folder)
    assert stage_folder(tmp_path) == (None, None)


def _five_stages(root: Path) -> Path:
    """``splatrl reward_model`` (target ... reward_model: five stages and the lattice's ground truth)
    on a very small config into ``root``."""
    p = subprocess.run(
        [SPLATRL, "reward_model", "--configfile", "config/tiny.yaml", "--set", "gs.iterations=40",
         "--set", "psnr_grid.n_views=8", "--set", "reward_model.epochs=50", "--results", str(root)],
        cwd=ROOT, capture_output=True, text=True, timeout=SAFETY_S,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return root


@pytest.fixture(scope="module")
def tiny_results(tmp_path_factory) -> Path:
    """One run of the five stages (the damaged-file tests damage copies of its folders; slow, as
    the run takes tens of seconds)."""
    return _five_stages(tmp_path_factory.mktemp("run_a"))


def _folder(root: Path, stage: str) -> Path:
    (folder,) = [d for d in (root / stage).iterdir() if not d.name.startswith(".")]
    return folder


@pytest.mark.slow
def test_two_runs_are_byte_identical_except_timings(tiny_results, tmp_path_factory):
    """Same seed, same machine: every file of every stage equal, timings.json aside."""
    a, b = tiny_results, _five_stages(tmp_path_factory.mktemp("run_b"))
    for stage in ("target", "dataset", "coarse_gs", "lattice_gt", "psnr_grid", "reward_model"):
        fa, fb = _folder(a, stage), _folder(b, stage)
        assert fa.name == fb.name, f"{stage}: keys differ (was the package's source edited between the runs?)"
        names = sorted(p.relative_to(fa).as_posix() for p in fa.rglob("*") if p.is_file())
        assert names == sorted(p.relative_to(fb).as_posix() for p in fb.rglob("*") if p.is_file()), stage
        assert "timings.json" in names and "stage.json" in names
        differ = [n for n in names if n != "timings.json" and (fa / n).read_bytes() != (fb / n).read_bytes()]
        assert differ == [], f"{stage}: {differ}"
    timings = json.loads((_folder(a, "coarse_gs") / "timings.json").read_text())
    assert {"stage_wall_s", "train_time_s", "train_curve_elapsed_s"} <= set(timings)


def _copy_stage(tiny_results, tmp_path, stage) -> Path:
    src = _folder(tiny_results, stage)
    dst = tmp_path / "results" / stage / src.name
    shutil.copytree(src, dst)
    return dst


@pytest.mark.slow
def test_truncated_png_names_file_and_dataset_stage(tiny_results, tmp_path):
    from splatrl.render.dataset import load_views

    ds = _copy_stage(tiny_results, tmp_path, "dataset")
    png = ds / "images" / "train" / "0003.png"
    _truncate(png)
    with pytest.raises(StageFileError) as e:
        load_views(ds, "train")
    assert str(png) in str(e.value) and "stage 'dataset'" in str(e.value) and "RGB image PNG" in str(e.value)
    png.unlink()
    with pytest.raises(FileNotFoundError, match=r"0003\.png does not exist.*stage 'dataset'"):
        load_views(ds, "train")


@pytest.mark.slow
def test_misshaped_png_and_camera_record_are_named(tiny_results, tmp_path):
    from PIL import Image

    from splatrl.render.dataset import load_views

    ds = _copy_stage(tiny_results, tmp_path, "dataset")
    Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(ds / "images" / "eval" / "0000.png")
    with pytest.raises(StageFileError, match=r"0000\.png is not an RGB image PNG of shape \(48, 48, 3\)"):
        load_views(ds, "eval")
    _truncate(ds / "transforms_train.json")
    with pytest.raises(StageFileError, match=r"transforms_train\.json is not the train split's camera record"):
        load_views(ds, "train")


@pytest.mark.slow
def test_truncated_gaussian_model_names_file_and_stage(tiny_results, tmp_path):
    from splatrl.gs.model import GaussianModel

    gs = _copy_stage(tiny_results, tmp_path, "coarse_gs")
    _truncate(gs / "model.pt")
    with pytest.raises(StageFileError, match=r"model\.pt is not a splatrl GaussianModel file.*stage 'coarse_gs'"):
        GaussianModel.load(gs / "model.pt")
    (gs / "model.pt").write_bytes(b"")
    with pytest.raises(StageFileError, match=r"model\.pt.*stage 'coarse_gs'"):
        GaussianModel.load(gs / "model.pt")
    (gs / "model.pt").unlink()
    with pytest.raises(FileNotFoundError, match=r"model\.pt does not exist"):
        GaussianModel.load(gs / "model.pt")


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "wrong_arrays", "nan_weights"])
def test_damaged_reward_model_names_file_and_stage(tiny_results, tmp_path, damage):
    from splatrl.reward.model import MODEL_FORMAT, SunSHRewardMap

    rm = _copy_stage(tiny_results, tmp_path, "reward_model")
    path = rm / "reward_model.npz"
    if damage == "truncate":
        _truncate(path, 0.6)
    elif damage == "garbage":
        path.write_bytes(b"\x93NUMPY" + os.urandom(200))
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "wrong_arrays":
        with open(path, "wb") as f:
            np.savez(f, format=np.array(MODEL_FORMAT), degree=np.array(2))  # no weights
    else:
        model = SunSHRewardMap.load(path)
        model.weights[0][0, 0] = np.nan
        model.save(path)
    with pytest.raises(StageFileError) as e:
        SunSHRewardMap.load(path)
    assert str(path) in str(e.value) and "stage 'reward_model'" in str(e.value)


@pytest.mark.slow
def test_damaged_psnr_grid_and_target_name_file_and_stage(tiny_results, tmp_path):
    from splatrl.reward.evaluate import grid_eclipse_gate, load_psnr_grid
    from splatrl.target import load_target

    grid = _copy_stage(tiny_results, tmp_path, "psnr_grid")
    import pandas as pd

    table = pd.read_csv(grid / "psnr_grid.csv")
    table.loc[(~table["eclipse"].astype(bool)).to_numpy().nonzero()[0][0], "reward"] = np.inf
    table.to_csv(grid / "psnr_grid.csv", index=False)
    with pytest.raises(StageFileError, match=r"non-finite reward.*stage 'psnr_grid'"):
        load_psnr_grid(grid)
    (grid / "psnr_grid.csv").write_text("context,psnr\n1,2\n")
    with pytest.raises(StageFileError, match=r"psnr_grid\.csv is not a PSNR-grid table.*missing column"):
        load_psnr_grid(grid)
    (grid / "psnr_grid.csv").write_text("")
    with pytest.raises(StageFileError, match=r"stage 'psnr_grid'"):
        load_psnr_grid(grid)
    _truncate(grid / "grid_meta.json")
    with pytest.raises(StageFileError, match=r"grid_meta\.json.*stage 'psnr_grid'"):
        grid_eclipse_gate(grid, None)
    tgt = _copy_stage(tiny_results, tmp_path, "target")
    _truncate(tgt / "faces.npz")
    with pytest.raises(StageFileError, match=r"faces\.npz.*stage 'target'"):
        load_target(tgt)
    (tgt / "target.json").unlink()
    with pytest.raises(FileNotFoundError, match=r"target\.json does not exist.*stage 'target'"):
        load_target(tgt)


# -- numerical guards -----------------------------------------------------------------------------------


def test_check_finite_names_quantity_and_step():
    import torch

    check_finite("loss", 1.0, 3)
    check_finite("grad", torch.ones(3), 3)
    with pytest.raises(NonFiniteError, match=r"loss is not finite at step 7"):
        check_finite("loss", float("nan"), 7)
    with pytest.raises(NonFiniteError, match=r"gradient of means is not finite at step 2 \(gs\): 1 of 4"):
        check_finite("gradient of means", torch.tensor([1.0, float("inf"), 0.0, 2.0]), 2, "gs")
    check_step(np.zeros(5), 0.5, 1)
    with pytest.raises(NonFiniteError, match=r"observation is not finite at step 9"):
        check_step(np.array([0.0, np.nan]), 0.5, 9)
    with pytest.raises(NonFiniteError, match=r"reward is not finite at step 4"):
        check_step(np.zeros(2), float("inf"), 4)


def test_check_finite_float_arrays_fast_path():
    """Float arrays are checked by their sum first: a non-finite entry is still found, and finite
    entries whose sum overflows still pass."""
    check_finite("observation", np.full((4, 3), 3e38, dtype=np.float32), 1)  # the float32 sum is inf
    for bad in (np.inf, -np.inf, np.nan):
        a = np.zeros((4, 114), dtype=np.float32)
        a[2, 7] = bad
        with pytest.raises(NonFiniteError, match=r"observation is not finite at step 5 \(env\): 1 of 456 entries"):
            check_step(a, np.zeros(4, np.float32), 5)


def test_reward_model_fit_stops_on_a_non_finite_loss():
    from splatrl.reward.config import RewardModelConfig
    from splatrl.reward.model import fit_sun_sh_reward_map

    rng = np.random.default_rng(0)
    s = np.repeat(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), 20, axis=0)
    v = rng.normal(size=(40, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    r = rng.random(40)
    with pytest.raises(NonFiniteError, match=r"reward-model fit loss \(MSE\) is not finite at step \d+"):
        fit_sun_sh_reward_map(s, v, r, RewardModelConfig.default(epochs=200, lr=1e12, weight_decay=0.0))


def test_non_finite_stage_leaves_nothing_complete(tmp_path, base_config, monkeypatch):
    import splatrl.stages.target as tgt

    def diverge(cfg, inputs, out):
        (Path(out) / "half.txt").write_text("x")
        check_finite("loss", float("nan"), 12)

    monkeypatch.setattr(tgt, "run", diverge)
    spec = plan(deep_update(base_config, {"target": {"span_m": 2.4}}))["target"].spec(tmp_path)
    with pytest.raises(NonFiniteError, match="step 12"):
        run_spec(spec)
    assert not Path(spec["out"]).exists() and not list(Path(spec["out"]).parent.glob(".tmp-*"))
