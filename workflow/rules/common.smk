# Config validation, the content-hashed plan, and input/param functions shared by all rules.
import json
import os
from pathlib import Path

import yaml
from snakemake.exceptions import WorkflowError

from splatrl.pipeline import validate as validate_config
from splatrl.pipeline import STAGES, all_jobs, critical_path, damaged_folders, plan

# Stops the run before any job with a message naming the offending key.
validate_config(config)

RESULTS = Path("results")

# Threads of a multi-threaded job: this machine's cores, lowered by Snakemake to --cores (and
# overridden by --set-threads or a profile). A plain number: `threads: workflow.cores` made
# `snakemake --unlock` (which defines no cores) fail.
JOB_THREADS = os.cpu_count() or 1
JOBS = plan(config)
ALL_JOBS = all_jobs(JOBS)

# A folder at a job's key that is not a complete stage folder (empty, files missing or resized)
# would count as done for Snakemake: stop before any job and name it.
_DAMAGED = damaged_folders(ALL_JOBS.values(), RESULTS)
if _DAMAGED:
    raise ValueError(
        "incomplete or altered stage folder(s); remove them and rerun:\n"
        + "\n".join(f"  rm -r {p}    # {state}" for p, state in _DAMAGED)
    )
STAGE_NAMES = set(STAGES)
# Per stage its rule's threads and resources, its cluster sizes and its report entry
# (workflow/stages.yaml); rows in the registry's order. workflow/rules/stages.smk makes the rules.
STAGE_TABLE_FILE = Path(workflow.basedir) / "workflow" / "stages.yaml"
_ROWS = yaml.safe_load(STAGE_TABLE_FILE.read_text())["stages"]
if set(_ROWS) != STAGE_NAMES:
    raise ValueError(
        f"{STAGE_TABLE_FILE}: stages without a row: {sorted(STAGE_NAMES - set(_ROWS))}; "
        f"rows without a stage: {sorted(set(_ROWS) - STAGE_NAMES)}"
    )
for _s, _r in _ROWS.items():
    _t = (_r or {}).get("threads")
    if not (_t == "cores" or isinstance(_t, int) and _t >= 1) or not {"mem_mb", "runtime"} <= set((_r or {}).get("local") or {}):
        raise ValueError(f"{STAGE_TABLE_FILE}: row {_s!r}: needs threads (cores or a number >= 1) and local: "
                         f"{{mem_mb, runtime}}, got {_r!r}")
    if not isinstance((_r or {}).get("est_s"), (int, float)):
        raise ValueError(f"{STAGE_TABLE_FILE}: row {_s!r}: needs est_s (seconds of one job at the default config)")
    if (_r or {}).get("uses", "cores") != "cores":
        raise ValueError(f"{STAGE_TABLE_FILE}: row {_s!r}: uses must be cores (or absent), got {_r['uses']!r}")
STAGE_TABLE = {s: _ROWS[s] for s in STAGES}
# The cores a run may use: this machine's, at most --cores (no cores: `snakemake --unlock`).
try:
    _CORES = workflow.cores
except WorkflowError:  # no --cores given (`snakemake --unlock`): reading it raises
    _CORES = None
RUN_CORES = min(JOB_THREADS, _CORES) if _CORES else JOB_THREADS


def kernel_threads(row):
    """The threads a job's command is given: its claim, or for a row with `uses: cores` the run's
    cores (at least the claim: on a cluster the profile's set-threads sets the claim to the
    allocation's CPUs). The job itself never takes more than the CPUs it may run on."""
    if row.get("uses") == "cores":
        return lambda wildcards, threads: max(int(threads), RUN_CORES)
    return lambda wildcards, threads: int(threads)
# Critical path first: a job's priority is the estimated seconds from its start to the end of the
# longest chain of jobs that depends on it (splatrl.pipeline.critical_path), so that with free
# cores Snakemake starts the job that holds up the end of the run soonest.
PRIORITY = critical_path(ALL_JOBS.values(), {s: r["est_s"] for s, r in STAGE_TABLE.items()})


def job_priority(stage):
    return lambda w: PRIORITY.get((stage, w.key), 0)


wildcard_constraints:
    key="[0-9a-f]{12}",


def path_of(name):
    """Folder of the planned job ``name`` (a stage, or stage + variant)."""
    return str(JOBS[name].path(RESULTS))


def _job(stage, key):
    try:
        return ALL_JOBS[(stage, key)]
    except KeyError:
        raise ValueError(f"results/{stage}/{key} is not a job of this configuration (see `splatrl plan`)")


def job_inputs(stage):
    return lambda w: {role: str(j.path(RESULTS)) for role, j in _job(stage, w.key).inputs.items()}


def job_spec(stage):
    return lambda w: json.dumps(_job(stage, w.key).spec(RESULTS), sort_keys=True)


def stage_log(stage):
    return f"results/logs/{stage}/{{key}}.log"


def stage_benchmark(stage):
    return f"results/benchmarks/{stage}/{{key}}.tsv"


def paths_of_stage(stage):
    """Folders of every planned job of ``stage`` (all its variants)."""
    return sorted(str(j.path(RESULTS)) for j in JOBS.values() if j.stage == stage)
