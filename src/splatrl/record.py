"""Study records in the repository: what a sweep or a sensitivity study measured, kept beside the
code that summarises it, so that its numbers survive the machine they were measured on.

A record (``docs/results/<study>/``) mirrors the inputs of the study's summary stage: one folder per
input role (``table1_seed<s>/`` with ``table1.csv``, ``table1.md`` and the capture-set tables for a
sweep; ``table1_<setting>_seed<s>/`` and ``mechanism_<setting>/`` for a sensitivity study), the
summary stage's outputs in ``summary/``, the exact merged config (``config.yaml``) and
``RECORD.json`` (the commit, whether its tree had uncommitted changes, the command, the date, the
summary job's config slice, which roles are still missing, and the commit each recorded role came
from, ``role_commits``, and the content key of its job, ``role_keys``; a role recomputed by
another job, at a later commit whose sources give it another key, lists under ``reproduced`` the
earlier commits whose recorded bytes it reproduced, or under ``replaced`` those it did not).
Because the layout is the summary
stage's own input layout, :func:`resummarise` reruns that stage's ``run`` on the record with the
current code, and :func:`check` compares the result with the recorded summary file by file: a
record that drifts from the statistics code fails loudly instead of lying quietly.

Recording is incremental: ``splatrl record`` copies whatever input folders are finished (a study
can be committed seed by seed and resumed where its record stops) and the summary once it exists.
A study resumed at a later commit (whose source digests give its jobs other keys) keeps the seeds
recorded before with their own commits (``role_commits``), provided the merged config is the same
but for the study's seed list, which may grow (:data:`SEEDS_KEYS`: a study extended by more seeds
keeps the ones it has); once every input is recorded, the summary is then computed by the summary
stage's code from the record itself.
"""

from __future__ import annotations

import copy
import datetime
import importlib
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

from splatrl.core.stagefiles import MECHANISM_FILE, METRICS_FILE, STAGE_FILE, TABLE1_FILE, UNMANIFESTED, stage_state

RECORD_FILE = "RECORD.json"
CONFIG_FILE = "config.yaml"  # the exact merged config of the study
SUMMARY_DIR = "summary"
INTERIM_DIR = "interim"
"""A sensitivity record's summary of the settings complete so far, while others are missing."""
KINDS = {"sweep": "sweep_summary", "sensitivity": "sensitivity_summary"}
"""Study kind -> the summary job (and stage) whose inputs and outputs a record keeps."""
SEEDS_KEYS = {"sweep": ("sweep", "seeds"), "sensitivity": ("sensitivity", "seeds")}
"""Study kind -> (section, key) of its seed list in the merged config: the one part of the config
that a resumed record may change, and only by adding seeds."""
SUMMARY_SUFFIXES = (".csv", ".md", ".json", ".png")
COMPARED_SUFFIXES = (".csv", ".md", ".json")
"""Summary files :func:`check` compares byte for byte (figures are redrawn, not compared)."""


def input_files() -> tuple[str, ...]:
    """Files kept of each input folder (those it has): the tables and numbers, not models or images
    (imported here: the ``table1`` stage module loads the reconstruction code)."""
    from splatrl.stages.table1 import CAPTURE_OVERLAP_FILE, CAPTURE_SETS_FILE, CAPTURE_SETS_MD, ORDERING_FILE, TABLE1_MD

    return (TABLE1_FILE, TABLE1_MD, CAPTURE_SETS_FILE, CAPTURE_SETS_MD, CAPTURE_OVERLAP_FILE, ORDERING_FILE,
            MECHANISM_FILE, METRICS_FILE)  # fmt: skip


def _git(root: Path, *args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def record_study(kind: str, cfg: dict, jobs: dict, results: Path, dest: Path, command: str,
                 repo: Path | None = None) -> dict:  # fmt: skip
    """Copy the finished inputs (and the summary, once finished) of ``jobs[KINDS[kind]]`` from
    ``results`` into ``dest``; write ``config.yaml`` and ``RECORD.json``; return the record doc.
    Folders already in ``dest`` are replaced by the current ones. Raises ValueError when the plan has
    no such summary job or a folder is damaged (never records a partial folder)."""
    if kind not in KINDS:
        raise ValueError(f"record: study kind must be one of {sorted(KINDS)}, got {kind!r}")
    name = KINDS[kind]
    if name not in jobs:
        raise ValueError(f"record: this configuration plans no {name} job (a {kind} study needs "
                         f"{'sweep.seeds' if kind == 'sweep' else 'sensitivity.settings and seeds'})")  # fmt: skip
    summary = jobs[name]
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    root = Path(repo) if repo is not None else Path(__file__).resolve().parents[2]
    commit = _git(root, "rev-parse", "HEAD")
    before = _earlier_roles(dest, kind, cfg)
    old_doc = read_record(dest) if before else {}
    reproduced = {r: list(c) for r, c in old_doc.get("reproduced", {}).items()}
    replaced = {r: list(c) for r, c in old_doc.get("replaced", {}).items()}
    old_keys = old_doc.get("role_keys", {})
    recorded, missing, role_commits, role_keys = [], [], {}, {}
    kept = input_files()
    for role, job in sorted(summary.inputs.items()):
        src = job.path(results)
        state = stage_state(src)
        if state == "missing":
            if role in before and (dest / role).is_dir():  # recorded earlier (at its own commit)
                recorded.append(role)
                role_commits[role] = before[role]
                if role in old_keys:
                    role_keys[role] = old_keys[role]
            else:
                missing.append(role)
            continue
        if state != "complete":
            raise ValueError(f"record: input {role!r} at {src} is {state}; rerun it before recording")
        files = [src / f for f in kept if (src / f).is_file()]
        recomputed = role in before and before[role] != commit and old_keys.get(role) != job.key
        if recomputed and (dest / role).is_dir():  # another job (other sources or config) for this role
            same = _same_files(dest / role, files)
            history = reproduced if same else replaced
            history[role] = sorted({*history.get(role, []), before[role]})
            if not same:
                print(f"record: {role} recomputed at {commit[:10]} differs from its record at {before[role][:10]}; "
                      f"the record now holds the new folder (RECORD.json 'replaced')", file=sys.stderr)  # fmt: skip
        replace_folder(dest / role, files)
        recorded.append(role)
        role_commits[role] = commit
        role_keys[role] = job.key
    src = summary.path(results)
    state = stage_state(src)
    if state not in ("missing", "complete"):
        raise ValueError(f"record: the summary at {src} is {state}; rerun it before recording")
    for stale in (SUMMARY_DIR, INTERIM_DIR):  # a summary of other inputs would not match the record
        if (dest / stale).exists():
            shutil.rmtree(dest / stale)
    doc = {
        "kind": kind, "summary_stage": name, "summary_key": summary.key, "summary_cfg": summary.cfg,
        "commit": commit, "uncommitted_changes": bool(_git(root, "status", "--porcelain", "src")),
        "role_commits": role_commits, "role_keys": role_keys, "commits": sorted(set(role_commits.values())),
        "recorded_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": command, "roles": recorded, "missing": missing, "summary": False,
        "reproduced": reproduced, "replaced": replaced,
    }  # fmt: skip
    if missing:
        doc["interim"] = interim_plan(doc)
    (dest / CONFIG_FILE).write_text(yaml.safe_dump(cfg, sort_keys=False))
    _write_record(dest, doc)
    if doc.get("interim"):
        with tempfile.TemporaryDirectory() as tmp:
            fresh = resummarise(dest, Path(tmp) / INTERIM_DIR, interim=True)
            replace_folder(dest / INTERIM_DIR, summary_files(fresh))
    if not missing:
        if state == "complete" and all(c == commit for c in role_commits.values()):
            replace_folder(dest / SUMMARY_DIR, summary_files(src))
        else:  # inputs recorded at other commits: the summary stage's code on the record itself
            with tempfile.TemporaryDirectory() as tmp:
                fresh = resummarise(dest, Path(tmp) / SUMMARY_DIR)
                replace_folder(dest / SUMMARY_DIR, summary_files(fresh))
        doc["summary"] = True
        _write_record(dest, doc)
    return doc


def summary_files(folder: Path) -> list[Path]:
    """What a record keeps of a summary stage's folder: its tables, texts and PNG figures, without
    the stage's own bookkeeping (``stage.json``, timings) or PDFs."""
    return [f for f in sorted(folder.iterdir()) if f.suffix in SUMMARY_SUFFIXES and f.name not in UNMANIFESTED]


def _same_files(folder: Path, files: list[Path]) -> bool:
    """Whether ``folder`` holds exactly ``files``, byte for byte."""
    have = sorted(f.name for f in folder.iterdir() if f.is_file())
    return have == sorted(f.name for f in files) and all((folder / f.name).read_bytes() == f.read_bytes() for f in files)


def _write_record(dest: Path, doc: dict) -> None:
    """``RECORD.json``: its fields sorted, the values inside them in their own order (a
    sensitivity study's settings are listed, and summarised, in the config's order)."""
    (dest / RECORD_FILE).write_text(json.dumps({k: doc[k] for k in sorted(doc)}, indent=2) + "\n")


def _earlier_roles(dest: Path, kind: str, cfg: dict) -> dict[str, str]:
    """Roles that an earlier ``splatrl record`` of the same study put in ``dest``, with the commit
    each was recorded at ({} for a new record). Resuming a study at a later commit keeps them, and so
    does extending it by more seeds (:data:`SEEDS_KEYS`); a record of another kind, of another merged
    config or of seeds this study no longer has raises ValueError (its seeds are another
    experiment's and must not be mixed into this one)."""
    if not (dest / RECORD_FILE).is_file():
        return {}
    doc = read_record(dest)
    old_cfg = yaml.safe_load((dest / CONFIG_FILE).read_text()) if (dest / CONFIG_FILE).is_file() else None
    new_cfg = yaml.safe_load(yaml.safe_dump(cfg, sort_keys=False))
    if doc.get("kind") != kind or not isinstance(old_cfg, dict):
        raise ValueError(f"record: {dest} holds a {doc.get('kind')} record without this study's {CONFIG_FILE}; "
                         f"record this {kind} study into a new folder")  # fmt: skip
    (old_rest, old_seeds), (new_rest, new_seeds) = _without_seeds(old_cfg, kind), _without_seeds(new_cfg, kind)
    if old_rest != new_rest or (old_seeds != new_seeds and not (
            isinstance(old_seeds, list) and isinstance(new_seeds, list) and set(old_seeds) <= set(new_seeds))):
        gone = sorted(set(old_seeds) - set(new_seeds)) if isinstance(old_seeds, list) and isinstance(new_seeds, list) else []
        why = f"seeds {gone} recorded there are not in this study" if old_rest == new_rest and gone else "another configuration"
        raise ValueError(f"record: {dest} holds a {doc.get('kind')} record of {why} (its {CONFIG_FILE}); "
                         f"record this study into a new folder (a study may only add seeds)")  # fmt: skip
    return {role: doc.get("role_commits", {}).get(role, doc["commit"]) for role in doc["roles"]}


def _without_seeds(cfg: dict, kind: str) -> tuple[dict, object]:
    """(the merged config without the study's seed list, that list or None)."""
    section, key = SEEDS_KEYS[kind]
    rest = copy.deepcopy(cfg)
    seeds = rest[section].pop(key, None) if isinstance(rest.get(section), dict) else None
    return rest, seeds


def replace_folder(folder: Path, files: list[Path]) -> None:
    """``folder`` holding exactly copies of ``files`` (written aside, then renamed into place)."""
    tmp = folder.with_name(f".tmp-{folder.name}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for f in files:
        shutil.copyfile(f, tmp / f.name)
    shutil.rmtree(folder, ignore_errors=True)
    tmp.rename(folder)


def read_record(dest: Path) -> dict:
    path = Path(dest) / RECORD_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: {dest} is not a study record (splatrl record writes one)")
    return json.loads(path.read_text())


INTERIM_MIN_SEEDS = 2
"""Seeds a setting needs recorded to enter a sensitivity record's interim summary (a paired
interval needs two)."""
INTERIM_MIN_SWEEP_SEEDS = 3
"""Seeds a sweep record needs recorded for its interim summary (the summary stage's intervals and
tests over fewer say nothing)."""


def interim_plan(doc: dict) -> dict | None:
    """For a record with inputs missing: what to summarise in the meantime, or None.

    A sweep: the seeds recorded so far, once there are :data:`INTERIM_MIN_SWEEP_SEEDS`,
    ``{"cfg": summary cfg with sweep.seeds cut to them, "roles": [...], "seeds": [...],
    "not_run": [seeds still missing]}``.

    A sensitivity study: ``{"cfg", "roles", "run": [...], "not_run": [...], "seeds": {setting:
    [seeds recorded]}}``. A setting is summarised over the seeds recorded so far once its
    mechanism and at least :data:`INTERIM_MIN_SEEDS` seeds' tables are recorded (the summary's
    settings table gives each setting's seed count, and its paired statistics use the seeds both
    sides have); the interim needs the base (``default``) and at least one other such setting. Its
    summary cfg is the study's with ``variant.settings`` cut to the settings whose mechanism is
    recorded and ``variant.run`` to the summarised ones, so the summary stage's code runs on it
    unchanged."""
    have = set(doc["roles"])
    if doc.get("kind") == "sweep":
        sweep = doc["summary_cfg"].get("sweep", {})
        seeds = [s for s in sweep.get("seeds", []) if f"table1_seed{s}" in have]
        if len(seeds) < INTERIM_MIN_SWEEP_SEEDS:
            return None
        return {"cfg": {**doc["summary_cfg"], "sweep": {**sweep, "seeds": seeds}},
                "roles": [f"table1_seed{s}" for s in seeds], "seeds": seeds,
                "not_run": [s for s in sweep.get("seeds", []) if s not in seeds]}  # fmt: skip
    variant = doc["summary_cfg"].get("variant", {})
    settings, seeds = variant.get("settings", {}), variant.get("seeds", [])
    mechs = [n for n in settings if f"mechanism_{n}" in have]
    order = variant.get("run") or list(settings)
    recorded = {n: [s for s in seeds if f"table1_{n}_seed{s}" in have] for n in order}
    ran = [n for n in order if n in mechs and len(recorded[n]) >= INTERIM_MIN_SEEDS]
    if "default" not in ran or len(ran) < 2:
        return None
    cfg = {**doc["summary_cfg"], "variant": {**variant, "settings": {n: settings[n] for n in mechs}, "run": ran}}
    roles = sorted([f"mechanism_{n}" for n in mechs] + [f"table1_{n}_seed{s}" for n in ran for s in recorded[n]])
    return {"cfg": cfg, "roles": roles, "run": ran, "not_run": [n for n in order if n not in ran],
            "seeds": {n: recorded[n] for n in ran}}  # fmt: skip


def _json_form(x):
    """``x`` as it reads back from RECORD.json (tuples as lists, keys as strings)."""
    return json.loads(json.dumps(x))


def refresh_interim(dest: Path) -> bool:
    """Bring a record's interim plan (``RECORD.json`` ``interim``) and its ``interim/`` summary up
    to the current code's :func:`interim_plan` (e.g. a sweep recorded by code that kept no interim
    summary). Returns whether anything was rewritten; a complete record is left alone."""
    dest = Path(dest)
    doc = read_record(dest)
    if not doc["missing"]:
        return False
    plan = _json_form(interim_plan(doc))
    if doc.get("interim") == plan and (plan is None or (dest / INTERIM_DIR).is_dir()):
        return False
    doc["interim"] = plan
    _write_record(dest, doc)
    if plan is None:
        shutil.rmtree(dest / INTERIM_DIR, ignore_errors=True)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            fresh = resummarise(dest, Path(tmp) / INTERIM_DIR, interim=True)
            replace_folder(dest / INTERIM_DIR, summary_files(fresh))
    return True


def resummarise(dest: Path, out: Path, interim: bool = False) -> Path:
    """Run the record's summary stage with the current code on the recorded inputs into ``out``
    (``interim``: on the settings of its :func:`interim_plan`)."""
    doc = read_record(dest)
    if interim:
        plan = interim_plan(doc)
        if plan is None:
            need = (f"{INTERIM_MIN_SWEEP_SEEDS} seeds recorded" if doc.get("kind") == "sweep" else
                    f"a setting besides the base with {INTERIM_MIN_SEEDS} seeds recorded")  # fmt: skip
            raise ValueError(f"record {dest}: no interim summary before {need}")
        cfg, roles = plan["cfg"], plan["roles"]
    elif doc["missing"]:
        raise ValueError(f"record {dest}: inputs {doc['missing']} are not recorded yet; no summary can be made")
    else:
        cfg, roles = doc["summary_cfg"], doc["roles"]
    run = importlib.import_module(f"splatrl.stages.{doc['summary_stage']}").run
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    run(cfg, {role: Path(dest) / role for role in roles}, out)
    return out


def check(dest: Path) -> list[str]:
    """Differences between the recorded summary (or a sensitivity record's interim summary) and
    one recomputed from the recorded inputs by the current code ([] when they agree): one line per
    summary file that differs, is missing or is new."""
    doc = read_record(dest)
    if doc["missing"] and _json_form(interim_plan(doc)) != doc.get("interim"):
        return ["RECORD.json: its interim plan is not the current code's (splatrl record-check --rewrite)"]
    folder = SUMMARY_DIR if doc["summary"] else INTERIM_DIR if doc.get("interim") else None
    if folder is None:
        return []
    with tempfile.TemporaryDirectory() as tmp:
        fresh = resummarise(dest, Path(tmp) / folder, interim=folder == INTERIM_DIR)
        old = {f.name: f for f in (Path(dest) / folder).iterdir() if f.suffix in COMPARED_SUFFIXES}
        new = {f.name: f for f in fresh.iterdir() if f.suffix in COMPARED_SUFFIXES and f.name != STAGE_FILE}
        diffs = [f"{folder}/{n}: recorded but no longer written" for n in sorted(set(old) - set(new))]
        diffs += [f"{folder}/{n}: written by the current code but not recorded" for n in sorted(set(new) - set(old))]
        diffs += [f"{folder}/{n}: differs from the recomputed file" for n in sorted(set(old) & set(new))
                  if old[n].read_bytes() != new[n].read_bytes()]  # fmt: skip
    return diffs


FOLDERS_FILE = "folders.json"
"""A run's list of stage folders (``splatrl manifest write``): what another machine's run is
compared with, folder for folder (``splatrl manifest check``)."""


UNCOMPARED_PATTERNS = ("tensorboard/*/events.out.tfevents.*",)
"""Files of a stage folder that are listed but not compared: TensorBoard's event logs, whose names
hold the wall-clock time, host and PID of the run and whose records hold wall-clock times
(TensorBoard's format), so no two runs share them; the curves they log are also in
``train_curve.csv``, which is compared."""


def compared(files: dict) -> dict:
    """The entries of ``{relative name: digest or manifest entry}`` that runs are compared on (all
    but :data:`UNCOMPARED_PATTERNS`): ``splatrl manifest check``, the SLURM comparisons."""
    from fnmatch import fnmatch

    return {n: h for n, h in files.items() if not any(fnmatch(n, p) for p in UNCOMPARED_PATTERNS)}


def _manifest_digest(files: dict[str, str]) -> str:
    """SHA-256 of a folder's compared ``{relative name: sha256}`` (:func:`compared`, sorted JSON):
    equal exactly when every compared manifested file has the same bytes (``stage.json`` and
    ``timings.json`` are not manifested)."""
    import hashlib

    return hashlib.sha256(json.dumps(compared(files), sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _job_names(jobs: dict) -> dict[tuple[str, str], list[str]]:
    """(stage, key) -> the plan's names of that job (a job upstream of named ones only: its stage)."""
    from splatrl.pipeline import all_jobs

    names: dict[tuple[str, str], list[str]] = {}
    for name, job in jobs.items():
        names.setdefault((job.stage, job.key), []).append(name)
    return {sk: sorted(names.get(sk, [job.stage])) for sk, job in all_jobs(jobs).items()}


def folder_list(jobs: dict, results: Path, command: str = "") -> dict:
    """Every stage folder of the plan ``jobs`` under ``results`` as :data:`FOLDERS_FILE` records
    it: by ``<stage>/<key>`` its stage, job names, key, manifest digest and each file's SHA-256,
    with the numeric mode (:func:`splatrl.core.numerics.recipe_id`) the keys were computed under.
    Each folder is verified against its manifest first; a missing or altered one raises
    :class:`~splatrl.core.stagefiles.StageFileError` naming it (a list is of a whole, finished run)."""
    from splatrl.core import numerics
    from splatrl.core.stagefiles import StageFileError, verify_stage_folder

    folders, missing = {}, []
    for (stage, key), names in sorted(_job_names(jobs).items()):
        path = Path(results) / stage / key
        if not path.exists():
            missing.append(f"{path} ({', '.join(names)})")
            continue
        files = {rel: meta["sha256"] for rel, meta in sorted(verify_stage_folder(path)["manifest"].items())}
        folders[f"{stage}/{key}"] = {"stage": stage, "jobs": names, "key": key, "digest": _manifest_digest(files),
                                     "files": files}
    if missing:
        raise StageFileError(f"{len(missing)} stage folder(s) of the plan are missing; finish the run first:\n  "
                             + "\n  ".join(missing))
    return {"numerics": numerics.recipe_id(), "command": command, "commit": _git(Path.cwd(), "rev-parse", "HEAD"),
            "folders": folders}


def check_folders(doc: dict, results: Path, jobs: dict | None = None) -> list[str]:
    """Differences between a :func:`folder_list` ``doc`` and the stage folders under ``results``
    ([] when every recorded folder is there with the same bytes): one line per folder that is
    missing, incomplete or altered, or whose files differ (naming each file that differs, is
    missing or is new). With ``jobs`` (the current plan) a missing folder whose job the plan keys
    otherwise says so (the code, the config or the numeric mode changed), and the planned folder's
    files are compared instead."""
    from splatrl.core.stagefiles import StageFileError, verify_stage_folder

    planned: dict[str, str] = {}
    if jobs is not None:
        for (stage, key), names in _job_names(jobs).items():
            for name in names:
                planned[name] = f"{stage}/{key}"
    diffs = []
    for where, rec in sorted(doc["folders"].items()):
        label = f"{where} ({', '.join(rec['jobs'])})"
        path = Path(results) / where
        note = ""
        if not path.exists():
            other = {planned[n] for n in rec["jobs"] if n in planned} - {where}
            if len(other) != 1 or not (Path(results) / next(iter(other))).exists():
                hint = f"; the current plan keys it {', '.join(sorted(other))}" if other else ""
                diffs.append(f"{label}: missing{hint}")
                continue
            where = next(iter(other))
            path, note = Path(results) / where, f" [the current plan keys it {where}]"
        try:
            files = {rel: meta["sha256"] for rel, meta in verify_stage_folder(path)["manifest"].items()}
        except StageFileError as e:
            diffs.append(f"{label}: incomplete or altered ({e})")
            continue
        if _manifest_digest(files) == rec["digest"] and not note:
            continue
        old, files = compared(rec["files"]), compared(files)
        parts = [f"{n} differs" for n in sorted(set(old) & set(files)) if old[n] != files[n]]
        parts += [f"{n} missing" for n in sorted(set(old) - set(files))]
        parts += [f"{n} new" for n in sorted(set(files) - set(old))]
        if parts or note:
            diffs.append(f"{label}{note}: " + ("; ".join(parts) if parts else "same files"))
    return diffs
