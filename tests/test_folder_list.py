"""``splatrl manifest write|check`` (splatrl.record.folder_list / check_folders): a run's list of
stage folders with their manifest digests, and a comparison that names each folder and file that
differs or is missing, on a fake results tree and through the CLI on a real ``target`` folder."""

import json
import os
import subprocess
import sys
from pathlib import Path

import shutil

import pytest

from splatrl.core.stagefiles import STAGE_FILE, StageFileError, manifest
from splatrl.pipeline import load_config, plan
from splatrl.pipeline.keys import Job
from splatrl.record import check_folders, folder_list

ROOT = Path(__file__).resolve().parents[1]


def _folder(results: Path, job: Job, files: dict[str, bytes]) -> Path:
    """A finished stage folder of ``job`` holding ``files`` (its stage.json lists them)."""
    path = job.path(results)
    path.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (path / name).parent.mkdir(parents=True, exist_ok=True)
        (path / name).write_bytes(data)
    (path / STAGE_FILE).write_text(json.dumps({"stage": job.stage, "key": job.key, "manifest": manifest(path),
                                               "python": "3.x", "numerics": {"mode": "pinned"}}))  # fmt: skip
    return path


@pytest.fixture
def fake(tmp_path):
    target = Job("target", {}, {}, "a" * 12)
    dataset = Job("dataset", {}, {"target": target}, "b" * 12)
    jobs = {"dataset": dataset}  # target only upstream: listed under its stage name
    results = tmp_path / "results"
    _folder(results, target, {"target.ply": b"mesh"})
    _folder(results, dataset, {"views.npz": b"views", "sub/meta.json": b"{}"})
    return jobs, results


def test_a_list_matches_its_own_run_and_names_what_differs(fake, tmp_path):
    jobs, results = fake
    doc = folder_list(jobs, results, "cmd")
    assert sorted(doc["folders"]) == ["dataset/" + "b" * 12, "target/" + "a" * 12]
    rec = doc["folders"]["dataset/" + "b" * 12]
    assert rec["jobs"] == ["dataset"] and set(rec["files"]) == {"views.npz", "sub/meta.json"}
    assert doc["folders"]["target/" + "a" * 12]["jobs"] == ["target"]
    assert check_folders(doc, results, jobs) == []
    # stage.json's own fields (python, numerics, the machine's OpenBLAS settings) are not compared
    st = results / "target" / ("a" * 12) / STAGE_FILE
    st.write_text(json.dumps(dict(json.loads(st.read_text()), python="9.9")))
    assert check_folders(doc, results) == []
    # another run's bytes: a file differs, one is new, one is gone (each folder verified as complete)
    other = tmp_path / "other"
    _folder(other, jobs["dataset"].inputs["target"], {"target.ply": b"mesh"})
    _folder(other, jobs["dataset"], {"views.npz": b"VIEWS", "extra.csv": b"1"})
    (diff,) = check_folders(doc, other, jobs)
    assert diff.startswith("dataset/bbbbbbbbbbbb (dataset): ")
    assert "views.npz differs" in diff and "sub/meta.json missing" in diff and "extra.csv new" in diff
    # a folder altered after its stage, and a missing one
    (other / "dataset" / ("b" * 12) / "views.npz").write_bytes(b"XXXXX")
    shutil.rmtree(other / "target")
    diffs = check_folders(doc, other, jobs)
    assert any("dataset/bbbbbbbbbbbb" in d and "incomplete or altered" in d and "views.npz" in d for d in diffs)
    assert any(d.startswith("target/aaaaaaaaaaaa (target): missing") for d in diffs)


def test_a_changed_key_is_named_and_its_folder_compared(fake):
    jobs, results = fake
    doc = folder_list(jobs, results)
    rekeyed = {"dataset": Job("dataset", {}, {"target": jobs["dataset"].inputs["target"]}, "c" * 12)}
    _folder(results, rekeyed["dataset"], {"views.npz": b"views", "sub/meta.json": b"{}"})
    shutil.rmtree(results / "dataset" / ("b" * 12))
    (diff,) = check_folders(doc, results, rekeyed)
    assert "the current plan keys it dataset/cccccccccccc" in diff and "same files" in diff


def test_writing_a_list_of_an_unfinished_run_names_the_missing_folders(fake):
    jobs, results = fake
    shutil.rmtree(results / "target")
    with pytest.raises(StageFileError, match="(?s)1 stage folder.*target/aaaaaaaaaaaa \\(target\\)"):
        folder_list(jobs, results)


def test_the_cli_checks_a_run_against_a_list(tmp_path):
    """``splatrl manifest check`` on a real ``target`` folder: exit 0 when it matches, 1 naming
    the folder and file when a recorded digest differs."""
    results = tmp_path / "results"
    env = dict(os.environ, PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    run = subprocess.run(["splatrl", "target", "--results", str(results)], cwd=ROOT, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    target = plan(load_config([ROOT / "config" / "config.yaml"]))["target"]
    doc = folder_list({"target": target}, results)
    lst = tmp_path / "folders.json"
    lst.write_text(json.dumps(doc))
    ok = subprocess.run(["splatrl", "manifest", "check", str(lst), "--results", str(results)], cwd=ROOT, env=env,
                        capture_output=True, text=True)
    assert ok.returncode == 0 and "all 1 stage folders" in ok.stdout, ok.stdout + ok.stderr
    rec = doc["folders"][f"target/{target.key}"]
    name = sorted(rec["files"])[0]
    rec["files"][name], rec["digest"] = "0" * 64, "0" * 64
    lst.write_text(json.dumps(doc))
    bad = subprocess.run(["splatrl", "manifest", "check", str(lst), "--results", str(results)], cwd=ROOT, env=env,
                         capture_output=True, text=True)
    assert bad.returncode == 1 and f"target/{target.key} (target): {name} differs" in bad.stdout, bad.stdout


def test_tensorboard_event_logs_are_listed_but_not_compared(tmp_path):
    """Two runs of one job write event logs named by their time, host and PID: not a difference;
    any other file that differs still is."""
    target = Job("target", {}, {}, "c" * 12)
    jobs = {"target": target}
    run1, run2 = tmp_path / "r1", tmp_path / "r2"
    _folder(run1, target, {"policy.zip": b"w", "tensorboard/ppo_1/events.out.tfevents.1.vm.11.0": b"t1"})
    _folder(run2, target, {"policy.zip": b"w", "tensorboard/ppo_1/events.out.tfevents.2.vm.22.0": b"t2"})
    doc = folder_list(jobs, run1)
    assert "tensorboard/ppo_1/events.out.tfevents.1.vm.11.0" in doc["folders"]["target/" + "c" * 12]["files"]
    assert check_folders(doc, run2) == []
    (target.path(run2) / "policy.zip").write_bytes(b"x")
    _folder(run2, target, {})  # re-list the manifest with the changed file
    assert any("policy.zip differs" in d for d in check_folders(doc, run2))
