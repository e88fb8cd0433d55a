"""Content-hashed stages: the stage registry, job keys, the plan of one experiment, atomic runs.

A stage's output folder is ``results/<stage>/<key>/``. The key is a short SHA-256 of

  (a) the config values the stage reads (``Stage.reads``: top-level sections or dotted keys),
  (b) the keys of its input jobs (by role), and
  (c) a digest of the source files of the package modules it runs: the stage function's module
      and every ``splatrl`` module it imports, transitively (found statically, function-level
      imports included), with the package ``__init__`` files and the C sources of each package
      involved (not the config schema: it only validates, and a value it admits is in (a)),

so changing a value reruns exactly the stages that read it and those below, and setting it back
finds the old folder again. Snakemake (``workflow/rules/common.smk``) and the ``splatrl`` CLI both
call :func:`plan`, so they always agree on paths. A job runs into a hidden temporary folder
(``.tmp-<key>-<host>-<pid>``) that is renamed into place only when the stage function returns and
its ``stage.json`` records a manifest of every file (:mod:`splatrl.core.stagefiles`): a folder at a
key's path is complete, and :func:`splatrl.core.stagefiles.verify_stage_folder` tells when it was
altered since. Timings go to ``timings.json``; every other file is a function of the key.

The package in parts, lowest first: :mod:`~splatrl.pipeline.registry` (the stages: what each
reads, its input roles; the critical path that orders scheduling), :mod:`~splatrl.pipeline.keys` (config
slices, source digests, content keys, the job graph), :mod:`~splatrl.pipeline.plan` (the
experiment's design: which jobs one config plans, top to bottom) and
:mod:`~splatrl.pipeline.runner` (one job's atomic run). Their public names are re-exported here.
"""

from splatrl.pipeline.keys import (
    KEY_LENGTH,
    SOURCE_SUFFIXES,
    Job,
    all_jobs,
    config_slice,
    config_value,
    damaged_folders,
    job_key,
    make_job,
    ordered,
    source_digest,
    source_files,
)
from splatrl.pipeline.plan import (
    SENSITIVITY_RESERVED,
    completion_jobs,
    evaluation,
    experiment,
    experiment_jobs,
    load_config,
    plan,
    grid_job,
    plan_source,
    refine_job,
    reward_model_job,
    sensitivity_jobs,
    sweep_jobs,
    setting_config,
    validate,
)
from splatrl.pipeline.registry import STAGES, Stage, critical_path
from splatrl.pipeline.runner import SCRATCH_PREFIX, TMP_PREFIX, clean_stale_tmp, run_spec, scratch_path

__all__ = [
    "KEY_LENGTH", "SCRATCH_PREFIX", "SENSITIVITY_RESERVED", "SOURCE_SUFFIXES", "STAGES", "TMP_PREFIX",
    "Job", "Stage", "all_jobs", "clean_stale_tmp", "completion_jobs", "config_slice", "critical_path",
    "config_value", "damaged_folders", "evaluation", "experiment", "experiment_jobs", "job_key", "load_config", "make_job",
    "ordered", "plan", "plan_source", "grid_job", "refine_job", "reward_model_job", "run_spec", "scratch_path", "sensitivity_jobs", "setting_config",
    "source_digest", "source_files", "sweep_jobs", "validate",
]  # fmt: skip
