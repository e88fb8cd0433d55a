"""Study records (splatrl.record): recorded seed by seed, summarised by the summary stage's own code,
and every record in docs/results/ recomputed from its recorded tables with the current code."""

import json
import sys
from pathlib import Path

import pandas as pd
import pytest

from splatrl.core.stagefiles import manifest
from splatrl.pipeline import Job, run_spec
from splatrl.record import INTERIM_DIR, RECORD_FILE, SUMMARY_DIR, check, read_record, record_study
from test_sensitivity import _mechanism_folder
from test_stats import SWEEP, base_values, better_splatrl, write_table

ROOT = Path(__file__).resolve().parents[1]
RECORDS = sorted(p.parent for p in (ROOT / "docs" / "results").rglob(RECORD_FILE))


def _finished_table(results: Path, seed: int, tag: str = "") -> Job:
    job = Job(stage="table1", cfg={}, key=f"table{tag}{seed:06d}")
    folder = write_table(job.path(results), seed, better_splatrl(seed))
    (folder / "stage.json").write_text(json.dumps({"manifest": manifest(folder)}))
    return job


def _sweep_jobs(results: Path, seeds, finished, tag: str = "") -> dict:
    """The sweep summary job over ``seeds``, the tables of ``finished`` written (``tag`` in their keys:
    another tag, other jobs, as at a commit whose sources changed)."""
    inputs = {f"table1_seed{s}": (_finished_table(results, s, tag) if s in finished else
                                  Job(stage="table1", cfg={}, key=f"table{tag}{s:06d}")) for s in seeds}  # fmt: skip
    cfg = {"sweep": {**SWEEP, "seeds": list(seeds)}}
    return {"sweep_summary": Job(stage="sweep_summary", cfg=cfg, inputs=inputs, key="summary00001")}


@pytest.mark.slow
def test_a_sweep_is_recorded_seed_by_seed_and_its_summary_recomputed(tmp_path):
    results, dest = tmp_path / "results", tmp_path / "docs" / "results" / "study"
    jobs = _sweep_jobs(results, [0, 1, 2], finished={0, 1})
    doc = record_study("sweep", {"seed": 0}, jobs, results, dest, "test", repo=ROOT)
    assert doc["roles"] == ["table1_seed0", "table1_seed1"] and doc["missing"] == ["table1_seed2"]
    assert not doc["summary"] and not (dest / SUMMARY_DIR).exists() and check(dest) == []
    assert pd.read_csv(dest / "table1_seed1" / "table1.csv").equals(pd.read_csv(results / "table1" / "table000001" / "table1.csv"))
    # the last seed finishes, then the summary job runs: the record now holds everything
    _finished_table(results, 2)
    summary = jobs["sweep_summary"]
    run_spec(summary.spec(results))
    doc = record_study("sweep", {"seed": 0}, jobs, results, dest, "test", repo=ROOT)
    assert doc["missing"] == [] and doc["summary"] and read_record(dest)["summary_key"] == summary.key
    recorded = {f.name for f in (dest / SUMMARY_DIR).iterdir()}
    assert {"summary.md", "summary.csv", "comparisons.csv", "sweep_summary.png"} <= recorded
    assert "stage.json" not in recorded and "timings.json" not in recorded
    assert check(dest) == []
    # a recorded table that no longer gives its recorded summary is reported, file by file
    t = pd.read_csv(dest / "table1_seed1" / "table1.csv")
    t.loc[t["row"] == "splatrl_31", "chamfer"] *= 1.5
    t.to_csv(dest / "table1_seed1" / "table1.csv", index=False)
    diffs = check(dest)
    assert any(d.startswith("summary/summary.csv") for d in diffs) and any(d.startswith("summary/comparisons.csv") for d in diffs)
    from splatrl.cli import main

    assert main(["record-check", str(dest)]) == 1
    assert main(["record-check", str(dest), "--rewrite"]) == 0 and check(dest) == []


@pytest.mark.slow
def test_a_sweep_recorded_in_part_has_an_interim_summary_of_its_seeds_so_far(tmp_path):
    """Three of four seeds recorded: the interim summary is the summary stage's over those three
    (checked like a full one, and rewritten when a record from code without it is refreshed); the
    last seed replaces it by the full summary."""
    import shutil

    from splatrl.cli import main
    from splatrl.record import INTERIM_MIN_SWEEP_SEEDS, refresh_interim

    results, dest = tmp_path / "results", tmp_path / "rec"
    jobs = _sweep_jobs(results, [0, 1, 2, 3], finished={0, 1})
    doc = record_study("sweep", {"seed": 0}, jobs, results, dest, "test", repo=ROOT)
    assert INTERIM_MIN_SWEEP_SEEDS == 3 and doc["interim"] is None and not (dest / INTERIM_DIR).exists()
    _finished_table(results, 2)
    doc = record_study("sweep", {"seed": 0}, jobs, results, dest, "test", repo=ROOT)
    assert doc["interim"]["seeds"] == [0, 1, 2] and doc["interim"]["not_run"] == [3] and not doc["summary"]
    assert "# Seed sweep: 3 seeds (0, 1, 2)" in (dest / INTERIM_DIR / "summary.md").read_text()
    assert check(dest) == []
    # a record written by code that kept no interim summary for a sweep: reported, then refreshed
    rec = read_record(dest)
    rec.pop("interim")
    (dest / RECORD_FILE).write_text(json.dumps(rec))
    shutil.rmtree(dest / INTERIM_DIR)
    assert any("interim plan" in d for d in check(dest))
    assert main(["record-check", str(dest), "--rewrite"]) == 0 and check(dest) == []
    assert (dest / INTERIM_DIR / "summary.csv").is_file() and not refresh_interim(dest)
    # the last seed and the summary job: the full summary replaces the interim one
    _finished_table(results, 3)
    run_spec(jobs["sweep_summary"].spec(results))
    doc = record_study("sweep", {"seed": 0}, jobs, results, dest, "test", repo=ROOT)
    assert doc["summary"] and "interim" not in doc and not (dest / INTERIM_DIR).exists() and check(dest) == []


@pytest.mark.slow
def test_a_study_resumed_at_a_later_commit_keeps_its_earlier_seeds(tmp_path, monkeypatch):
    import splatrl.record as record

    dest = tmp_path / "rec"
    first = _sweep_jobs(tmp_path / "results_a", [0, 1, 2], finished={0, 1})
    record_study("sweep", {"seed": 0}, first, tmp_path / "results_a", dest, "test", repo=ROOT)
    commit_a = read_record(dest)["commit"]
    # a later commit: other keys, so seeds 0 and 1 are not in its results; seed 2 is
    monkeypatch.setattr(record, "_git", lambda root, *a: "b" * 40 if a[0] == "rev-parse" else "")
    later = _sweep_jobs(tmp_path / "results_b", [0, 1, 2], finished={2})
    doc = record_study("sweep", {"seed": 0}, later, tmp_path / "results_b", dest, "test", repo=ROOT)
    assert doc["roles"] == ["table1_seed0", "table1_seed1", "table1_seed2"] and doc["missing"] == []
    assert doc["role_commits"] == {"table1_seed0": commit_a, "table1_seed1": commit_a, "table1_seed2": "b" * 40}
    assert doc["summary"] and check(dest) == []  # the summary stage's code on the record itself
    # another experiment (config) may not be mixed into this record
    with pytest.raises(ValueError, match="another configuration"):
        record_study("sweep", {"seed": 1}, later, tmp_path / "results_b", dest, "test", repo=ROOT)


def test_a_seed_recomputed_at_a_later_commit_says_whether_it_reproduced_its_record(tmp_path, monkeypatch, capsys):
    import splatrl.record as record

    dest = tmp_path / "rec"
    first = _sweep_jobs(tmp_path / "a", [0, 1], finished={0, 1})
    record_study("sweep", {"seed": 0}, first, tmp_path / "a", dest, "test", repo=ROOT)
    commit_a = read_record(dest)["commit"]
    doc = record_study("sweep", {"seed": 0}, first, tmp_path / "a", dest, "test", repo=ROOT)
    assert doc["reproduced"] == {} and doc["replaced"] == {}  # recorded again at the same commit: nothing to say
    # a later commit whose sources do not touch the tables' jobs records the same jobs: nothing to say
    monkeypatch.setattr(record, "_git", lambda root, *a: "e" * 40 if a[0] == "rev-parse" else "")
    doc = record_study("sweep", {"seed": 0}, first, tmp_path / "a", dest, "test", repo=ROOT)
    assert doc["reproduced"] == {} and doc["role_keys"] == {"table1_seed0": "table000000", "table1_seed1": "table000001"}
    commit_a = "e" * 40
    # a later commit whose sources give other jobs recomputes both seeds: seed 0 to the same bytes, seed 1 to others
    monkeypatch.setattr(record, "_git", lambda root, *a: "d" * 40 if a[0] == "rev-parse" else "")
    later = _sweep_jobs(tmp_path / "b", [0, 1], finished={0, 1}, tag="b")
    folder = tmp_path / "b" / "table1" / "tableb000001"
    t = pd.read_csv(folder / "table1.csv")
    t.loc[t["row"] == "coverage_31", "chamfer"] *= 1.01
    t.to_csv(folder / "table1.csv", index=False)
    (folder / "stage.json").write_text(json.dumps({"manifest": manifest(folder)}))
    doc = record_study("sweep", {"seed": 0}, later, tmp_path / "b", dest, "test", repo=ROOT)
    assert doc["reproduced"] == {"table1_seed0": [commit_a]} and doc["replaced"] == {"table1_seed1": [commit_a]}
    assert "table1_seed1 recomputed at dddddddddd differs from its record" in capsys.readouterr().err
    assert doc["role_commits"] == {"table1_seed0": "d" * 40, "table1_seed1": "d" * 40}
    assert pd.read_csv(dest / "table1_seed1" / "table1.csv").equals(t)  # the record holds the new folder
    # the history stays when the study is recorded again
    assert read_record(dest)["reproduced"] == {"table1_seed0": [commit_a]}
    doc = record_study("sweep", {"seed": 0}, later, tmp_path / "b", dest, "test", repo=ROOT)
    assert doc["reproduced"] == {"table1_seed0": [commit_a]} and doc["replaced"] == {"table1_seed1": [commit_a]}


def test_a_study_may_add_seeds_to_its_record_and_nothing_else(tmp_path, monkeypatch):
    import splatrl.record as record

    dest = tmp_path / "rec"
    cfg = {"seed": 0, "sweep": {**SWEEP, "seeds": [0, 1]}}
    record_study("sweep", cfg, _sweep_jobs(tmp_path / "a", [0, 1], finished={0, 1}), tmp_path / "a", dest, "test", repo=ROOT)
    commit_a = read_record(dest)["commit"]
    monkeypatch.setattr(record, "_git", lambda root, *a: "c" * 40 if a[0] == "rev-parse" else "")
    wider = {"seed": 0, "sweep": {**SWEEP, "seeds": [0, 1, 2, 3]}}
    doc = record_study("sweep", wider, _sweep_jobs(tmp_path / "b", [0, 1, 2, 3], finished={2}), tmp_path / "b", dest,
                       "test", repo=ROOT)  # fmt: skip
    assert doc["roles"] == ["table1_seed0", "table1_seed1", "table1_seed2"] and doc["missing"] == ["table1_seed3"]
    assert doc["role_commits"]["table1_seed0"] == commit_a and doc["role_commits"]["table1_seed2"] == "c" * 40
    assert check(dest) == []
    with pytest.raises(ValueError, match=r"seeds \[3\] recorded there are not in this study"):
        record_study("sweep", {"seed": 0, "sweep": {**SWEEP, "seeds": [0, 1, 2]}}, _sweep_jobs(tmp_path / "c", [0, 1, 2], set()),
                     tmp_path / "c", dest, "test", repo=ROOT)  # fmt: skip
    with pytest.raises(ValueError, match="another configuration"):
        record_study("sweep", {"seed": 0, "sweep": {**SWEEP, "seeds": [0, 1, 2, 3, 4], "confidence": 0.9}},
                     _sweep_jobs(tmp_path / "d", [0, 1, 2, 3, 4], set()), tmp_path / "d", dest, "test", repo=ROOT)  # fmt: skip


def _finished(job: Job, results: Path, write) -> Job:
    folder = write(job.path(results))
    (folder / "stage.json").write_text(json.dumps({"manifest": manifest(folder)}))
    return job


@pytest.mark.slow
def test_a_sensitivity_record_summarises_its_complete_settings_in_the_meantime(tmp_path):
    """Settings default and near complete, far missing a seed, one with a single seed: the record's
    interim summary covers default, near and far over the seeds each has (one, which cannot give a
    paired interval, listed as not run), check() recomputes it, and the full summary replaces it
    once everything is in."""
    from splatrl.stages import sensitivity_summary

    results, dest = tmp_path / "results", tmp_path / "rec"
    seeds = [0, 1, 2]
    settings = {"default": {}, "near": {"a": 1}, "far": {"b": 2}, "one": {"c": 3}}
    inputs = {}
    for i, name in enumerate(settings):
        inputs[f"mechanism_{name}"] = _finished(Job(stage="mechanism", cfg={}, key=f"mech{i:06d}"), results,
                                                lambda p, m=0.5 + 0.1 * i: _mechanism_folder(p, m))  # fmt: skip
        for s in seeds:
            job = Job(stage="table1", cfg={}, key=f"t{i}{s:05d}")
            wing = base_values(s)["wing_chamfer"] * (0.9 - 0.2 * i)
            if not (name == "far" and s == 2) and not (name == "one" and s > 0):
                job = _finished(job, results, lambda p, s=s, w=wing: write_table(p, s, {"wing_chamfer": w}))
            inputs[f"table1_{name}_seed{s}"] = job
    cfg = {"sweep": SWEEP, "variant": {"settings": settings, "run": list(settings), "seeds": seeds}}
    jobs = {"sensitivity_summary": Job(stage="sensitivity_summary", cfg=cfg, inputs=inputs, key="sens00001")}
    doc = record_study("sensitivity", {"seed": 0}, jobs, results, dest, "test", repo=ROOT)
    assert doc["missing"] == ["table1_far_seed2", "table1_one_seed1", "table1_one_seed2"] and not doc["summary"]
    assert doc["interim"]["run"] == ["default", "near", "far"] and doc["interim"]["not_run"] == ["one"]
    assert doc["interim"]["seeds"] == {"default": [0, 1, 2], "near": [0, 1, 2], "far": [0, 1]}
    comps = pd.read_csv(dest / INTERIM_DIR / "comparisons.csv")
    assert set(comps["setting"]) == {"default", "near", "far"}
    assert set(comps.loc[comps["setting"] == "far", "n_seeds"]) == {2} and set(comps.loc[comps["setting"] == "near", "n_seeds"]) == {3}
    effects = pd.read_csv(dest / INTERIM_DIR / "factor_effects.csv")
    assert set(effects.loc[effects["setting"] == "far", "n_seeds"]) == {2}  # paired with the base where both ran
    assert check(dest) == []
    t = pd.read_csv(dest / "table1_near_seed1" / "table1.csv")
    t.loc[t["row"] == "splatrl_31", "wing_chamfer"] *= 3.0
    t.to_csv(dest / "table1_near_seed1" / "table1.csv", index=False)
    assert any(d.startswith(f"{INTERIM_DIR}/comparisons.csv") for d in check(dest))
    # the last seed and the summary job: the full summary replaces the interim one
    _finished(inputs["table1_far_seed2"], results, lambda p: write_table(p, 2, {"wing_chamfer": 0.05}))
    for s in (1, 2):
        _finished(inputs[f"table1_one_seed{s}"], results, lambda p, s=s: write_table(p, s, {}))
    run_spec(jobs["sensitivity_summary"].spec(results))
    doc = record_study("sensitivity", {"seed": 0}, jobs, results, dest, "test", repo=ROOT)
    assert doc["summary"] and "interim" not in doc and not (dest / INTERIM_DIR).exists() and check(dest) == []


def test_recording_refuses_a_damaged_folder(tmp_path):
    results = tmp_path / "results"
    jobs = _sweep_jobs(results, [0, 1], finished={0, 1})
    (results / "table1" / "table000001" / "table1.csv").write_text("altered")
    with pytest.raises(ValueError, match="table1_seed1.*corrupt"):
        record_study("sweep", {}, jobs, results, tmp_path / "rec", "test", repo=ROOT)
    with pytest.raises(ValueError, match="plans no sensitivity_summary"):
        record_study("sensitivity", {}, jobs, results, tmp_path / "rec", "test", repo=ROOT)


@pytest.mark.parametrize("record", RECORDS, ids=[str(p.relative_to(ROOT / "docs" / "results")) for p in RECORDS])
def test_every_recorded_summary_matches_the_current_code(record):
    diffs = check(record)
    assert not diffs, (f"{record}: the recorded summary drifted from the current statistics code: {diffs}; "
                       f"`splatrl record-check --rewrite {record.relative_to(ROOT)}` recomputes it")  # fmt: skip
