"""Content-hashed stages: the stage registry, job keys, the plan of one experiment, atomic runs.

A stage's output folder is ``results/<stage>/<key>/``. The key is a short SHA-256 of

  (a) the config values the stage reads (``Stage.reads``: top-level sections or dotted keys),
  (b) the keys of its input jobs (by role), and
  (c) a digest of the source files of the package modules it runs: the stage function's module
      and every ``splatrl`` module it imports, transitively (found statically, function-level
      imports included), with the package ``__init__`` files and non-Python sources (C, schema)
      of each package involved,

so changing a value reruns exactly the stages that read it and those below, and setting it back
finds the old folder again. Snakemake (``workflow/rules/common.smk``) and the ``splatrl`` CLI both
call :func:`plan`, so they always agree on paths. A job runs into a hidden temporary folder
(``.tmp-<key>-<host>-<pid>``) that is renamed into place only when the stage function returns and
its ``stage.json`` records a manifest of every file (:mod:`splatrl.core.stagefiles`): a folder at a
key's path is complete, and :func:`splatrl.core.stagefiles.verify_stage_folder` tells when it was
altered since. Timings go to ``timings.json``; every other file is a function of the key.
"""

from __future__ import annotations

import ast
import copy
import hashlib
import importlib
import inspect
import json
import os
import shutil
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import splatrl
from splatrl import config
from splatrl.config import ConfigError, canonical
from splatrl.core.io import write_timings
from splatrl.core.stagefiles import STAGE_FILE, manifest, verify_stage_folder
from splatrl.design import MODELS, capture_roles, figure_roles, gs_models, rollout_roles, table1_models, table1_roles
from splatrl.validation import load_config, validate  # noqa: F401  (the one config check, re-exported)

KEY_LENGTH = 12
SOURCE_SUFFIXES = (".py", ".c", ".h", ".cpp")  # the schema only validates, so it is not here


@dataclass(frozen=True)
class Stage:
    """One step of the experiment."""

    name: str
    reads: tuple[str, ...]
    """Config sections or dotted keys the stage reads; only these enter its key."""
    inputs: tuple[str, ...]
    """Input roles, each filled by an upstream job (usually named after the upstream stage)."""
    doc: str = ""
    optional: tuple[str, ...] = ()
    """Input roles a job may leave out (e.g. the previous rollout of a second iteration); a role
    ending in ``*`` stands for any number of roles with that prefix (e.g. ``table1_seed*``)."""
    unread_by_kind: tuple[tuple[str, tuple[str, ...]], ...] = ()
    """(variant kind, sections) pairs: sections of ``reads`` a job of that ``variant["kind"]`` does
    not read, left out of its config slice and key (a Splat-RL policy never sees the coverage rule,
    so a sensitivity setting that changes only the rule shares it)."""

    def reads_for(self, variant: dict | None) -> tuple[str, ...]:
        """The sections a job with ``variant`` reads."""
        unread = dict(self.unread_by_kind).get((variant or {}).get("kind"), ())
        return tuple(r for r in self.reads if r not in unread)

    def allows(self, role: str) -> bool:
        """Whether ``role`` is one of this stage's input roles."""
        return role in self.inputs or any(
            role == o or (o.endswith("*") and role.startswith(o[:-1])) for o in self.optional)

    @property
    def module(self) -> str:
        """The stage's module, ``splatrl.stages.<name>``; its ``run(cfg, inputs, out)`` is the stage."""
        return f"splatrl.stages.{self.name}"

    @property
    def func(self):
        """``run(cfg: dict, inputs: dict[str, Path], out: Path)`` of the stage's module."""
        return importlib.import_module(self.module).run

    @property
    def takes_scratch(self) -> bool:
        """Whether the stage's ``run`` accepts ``scratch`` (a checkpoint folder, see :func:`run_spec`)."""
        return "scratch" in inspect.signature(self.func).parameters



STAGES: dict[str, Stage] = {
    s.name: s
    for s in [
        Stage(
            "target",
            reads=("target",),
            inputs=(),
            doc="procedural spacecraft mesh, part labels, materials, characteristic span D",
        ),
        Stage(
            "dataset",
            reads=("dataset", "orbit", "render", "seed"),
            inputs=("target",),
            doc="ground-truth training images (withheld cone) and the fixed evaluation set",
        ),
        Stage(
            "coarse_gs",
            reads=("gs", "seed"),
            inputs=("dataset",),
            doc="coarse Gaussian-splatting model trained on the withheld-cone dataset",
        ),
        Stage(
            "psnr_grid",
            reads=("psnr_grid", "geo_grid", "render"),
            inputs=("gs", "target", "dataset"),
            doc="PSNR and reward of a GS model over Sun contexts x view directions, and its geometric error grid",
        ),
        Stage(
            "reward_model",
            reads=("reward_model", "seed"),
            inputs=("psnr_grid",),
            doc="Sun-conditioned degree-4 SH reward model, fit report, polar heatmaps",
        ),
        Stage(
            "train_policy",
            reads=("env", "orbit", "coverage", "ppo", "seed"),
            inputs=(),
            optional=("reward_model", "dataset", "init_policy", "previous"),
            unread_by_kind=(("splatrl", ("coverage",)),),
            doc="sMDP PPO policy of one kind (splatrl: reward_model; coverage: dataset), curves, evaluation",
        ),
        Stage(
            "rollout",
            reads=("env", "orbit", "coverage", "rollout", "render", "seed"),
            inputs=("policy", "gs", "target", "dataset"),
            optional=("reward_model", "previous"),
            doc="deterministic 31-capture evaluation episode of a policy, captures rendered in the dataset format",
        ),
        Stage(
            "control",
            reads=("env", "orbit", "coverage", "render", "seed"),
            inputs=("gs", "target", "dataset"),
            optional=("psnr_grid",),
            doc="random-31 / oracle-31: 31 lit, mutually novel views without dynamics (random: a control; oracle: "
                "greedy by the coarse model's PSNR-grid reward, an upper reference)",
        ),
        Stage(
            "refine",
            reads=("gs", "refine", "seed"),
            inputs=("dataset", "captures_1"),
            optional=("captures_2",),
            doc="GS model from scratch on the coarse set plus one or two capture sets",
        ),
        Stage(
            "mesh",
            reads=("mesh",),
            inputs=("target", "dataset"),
            optional=("gs",),
            doc="TSDF mesh of a GS model's depth at fixed full-sphere views (without gs: the ground-truth floor)",
        ),
        Stage(
            "metrics",
            reads=("metrics", "seed"),
            inputs=("mesh", "target", "dataset"),
            optional=("gs",),
            doc="Chamfer, HD95, HD (/ D), withheld-wing distances and completeness, F-score, held-out PSNR",
        ),
        Stage(
            "table1",
            reads=(),
            inputs=table1_roles(),
            doc="the paper's Table 1 as measured, beside the published rows; Fig. 8 depth maps",
        ),
        Stage(
            "figures",
            reads=("env", "coverage"),
            inputs=figure_roles()[0],
            optional=figure_roles()[1],
            doc="the paper's Figures 3-7 (trajectories, captures, illumination, held-out PSNR change)",
        ),
        Stage("sweep_summary", reads=("sweep",), inputs=(), optional=("table1_seed*",), doc="statistics over seeds: IQM and bootstrap CIs per metric and model, paired differences"),
        Stage(
            "completion_summary",
            reads=("completion",),
            inputs=(),
            optional=("gs_seed*", "rollout1_seed*", "rollout2_seed*"),
            doc="completion study: per seed and float-level perturbation, the captures of both Splat-RL rollouts "
                "against the 62-image budget",
        ),
        Stage(
            "mechanism",
            reads=("dataset", "orbit", "coverage", "render", "metrics.withheld_part", "sensitivity.mechanism"),
            inputs=("target",),
            doc="geometry-only mechanism number of a setting: of the (view, Sun) pairs seeing the withheld wing lit, "
                "the fraction the coverage rule admits",
        ),
        Stage(
            "sensitivity_summary",
            reads=("sweep",),
            inputs=(),
            optional=("table1_*", "mechanism_*"),
            doc="sensitivity study: per setting the paired Splat-RL - coverage differences over seeds against its "
                "mechanism number",
        ),
    ]
}


EST_S: dict[str, float] = {
    # rough wall seconds of one job at the default config on 2 cores (README's measured run): the
    # weights of the critical-path priorities Snakemake schedules by; no key depends on them
    "target": 3, "dataset": 10, "coarse_gs": 50, "psnr_grid": 110, "reward_model": 25, "train_policy": 360,
    "rollout": 30, "control": 15, "refine": 55, "mesh": 12, "metrics": 12, "table1": 20, "figures": 25,
    "mechanism": 40, "sweep_summary": 10, "sensitivity_summary": 10, "completion_summary": 2,
}  # fmt: skip


def critical_path(jobs) -> dict[tuple[str, str], int]:
    """(stage, key) -> estimated seconds from the job's start to the end of the longest chain of
    jobs that (transitively) depend on it, its own :data:`EST_S` included, over ``jobs`` (all
    jobs of a plan, :func:`all_jobs`). Jobs on the critical path get the largest values; Snakemake
    uses them as priorities, so a free core goes to the job that holds up the end soonest."""
    jobs = list(jobs)
    dependents: dict[tuple[str, str], list] = {(j.stage, j.key): [] for j in jobs}
    for j in jobs:
        for dep in j.inputs.values():
            dependents.setdefault((dep.stage, dep.key), []).append(j)
    memo: dict[tuple[str, str], float] = {}

    def tail(j) -> float:
        k = (j.stage, j.key)
        if k not in memo:
            memo[k] = EST_S.get(j.stage, 10.0) + max((tail(d) for d in dependents.get(k, ())), default=0.0)
        return memo[k]

    return {(j.stage, j.key): int(round(tail(j))) for j in jobs}


@dataclass
class Job:
    """One stage instance: its config slice, its input jobs by role, and its content key."""

    stage: str
    cfg: dict
    inputs: dict[str, "Job"] = field(default_factory=dict)
    key: str = ""

    def path(self, results: Path) -> Path:
        return Path(results) / self.stage / self.key

    def spec(self, results: Path) -> dict:
        """What a runner needs: stage, key, config slice, input folders, output folder."""
        return {
            "stage": self.stage,
            "key": self.key,
            "cfg": self.cfg,
            "inputs": {role: str(j.path(results)) for role, j in self.inputs.items()},
            "out": str(self.path(results)),
        }


def _get(cfg: dict, dotted: str):
    cur = cfg
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            raise ConfigError(f"config key '{dotted}' is required by a stage but missing")
        cur = cur[part]
    return cur


def config_slice(stage: Stage, cfg: dict, variant: dict | None = None) -> dict:
    """The part of ``cfg`` a stage (job of ``variant``) reads, nested as in the config (top-level
    names kept), in :func:`splatrl.config.canonical` form: equal numbers have one spelling, hence
    one key."""
    out: dict = {}
    for dotted in stage.reads_for(variant):
        parts = dotted.split(".")
        cur = out
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = copy.deepcopy(_get(cfg, dotted))
    return canonical(out)


def _module_file(root: Path, mod: str) -> Path | None:
    """Source file of ``splatrl.<...>`` module ``mod`` (package ``__init__`` or ``.py``), or None."""
    rel = Path(*mod.split(".")[1:]) if "." in mod else Path()
    base = root / rel
    if (base / "__init__.py").exists():
        return base / "__init__.py"
    if base.with_suffix(".py").exists():
        return base.with_suffix(".py")
    return None


def _imports(path: Path) -> set[str]:
    """``splatrl`` modules named by the import statements of ``path`` (anywhere in the file)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.split(".")[0] == "splatrl")
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "splatrl":
            names.add(node.module)
            # ``from splatrl.x import y`` may name submodule x.y
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def _in_subpackage(path: Path, pkg_dir: Path) -> bool:
    """True when ``path`` lies in a sub-package of ``pkg_dir`` (a folder with an ``__init__.py``)."""
    d = path.parent
    while d != pkg_dir:
        if (d / "__init__.py").exists():
            return True
        d = d.parent
    return False


@lru_cache(maxsize=None)
def source_files(module: str, root: Path | None = None) -> tuple[Path, ...]:
    """Every source file the stage module ``module`` runs: its transitive ``splatrl`` imports,
    the ``__init__`` of each package on the way, and the non-Python sources (C) in those
    packages' folders outside sub-packages. ``root`` is the ``splatrl`` package folder."""
    root = Path(root or Path(splatrl.__file__).parent)
    if _module_file(root, module) is None:
        raise FileNotFoundError(f"module {module} not found under {root}")
    seen: set[str] = set()
    files: set[Path] = set()
    todo = [module]
    while todo:
        mod = todo.pop()
        if mod in seen:
            continue
        seen.add(mod)
        f = _module_file(root, mod)
        if f is None:  # ``from splatrl.x import name`` where name is not a module
            continue
        files.add(f)
        parts = mod.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parent packages run first
        todo.extend(_imports(f))
    for pkg_init in [f for f in files if f.name == "__init__.py"]:
        pkg = pkg_init.parent
        for extra in pkg.rglob("*"):
            if extra.suffix in SOURCE_SUFFIXES and extra.suffix != ".py" and not _in_subpackage(extra, pkg):
                files.add(extra)
    return tuple(sorted(files))


def source_digest(module: str, root: Path | None = None) -> str:
    """SHA-256 over the relative paths and bytes of :func:`source_files` of ``module``
    (memoised per file list, modification time and size, so planning thousands of jobs reads each
    source once)."""
    root = Path(root or Path(splatrl.__file__).parent)
    files = source_files(module, root)
    stamp = tuple((str(f), st.st_mtime_ns, st.st_size) for f in files for st in [f.stat()])
    return _digest(stamp, root)


@lru_cache(maxsize=None)
def _digest(stamp: tuple, root: Path) -> str:
    h = hashlib.sha256()
    for name, _, _ in stamp:
        f = Path(name)
        h.update(str(f.relative_to(root)).encode())
        h.update(b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()


def job_key(stage: Stage, cfg_slice: dict, inputs: dict[str, Job]) -> str:
    doc = {
        "stage": stage.name,
        "cfg": cfg_slice,
        "inputs": {role: j.key for role, j in sorted(inputs.items())},
        "source": source_digest(stage.module),
    }
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:KEY_LENGTH]


def make_job(stage_name: str, cfg: dict, variant: dict | None = None, **inputs: Job) -> Job:
    """A job of ``stage_name`` reading ``cfg`` with the given input jobs (by role).

    ``variant`` holds what tells repeated jobs of one stage apart (e.g. ``{"kind": "coverage"}`` of
    ``train_policy``); it enters the config slice as ``cfg["variant"]`` and so the key.
    """
    stage = STAGES[stage_name]
    missing = set(stage.inputs) - set(inputs)
    extra = {r for r in inputs if not stage.allows(r)}
    if missing or extra:
        raise ValueError(
            f"stage {stage_name}: inputs {sorted(inputs)} do not match roles {list(stage.inputs)}"
            f" (optional {list(stage.optional)})"
        )
    sl = config_slice(stage, cfg, variant)
    if variant:
        sl["variant"] = copy.deepcopy(variant)
    return Job(stage_name, sl, dict(inputs), job_key(stage, sl, inputs))


def plan(cfg: dict) -> dict[str, Job]:
    """Every job by name (a name is a stage, or stage + variant for repeated stages): the
    experiment at ``cfg["seed"]``, and, when ``sweep.seeds`` lists seeds, the experiment at each of
    them (``table1_seed<s>``) and their statistics (``sweep_summary``)."""
    jobs = experiment_jobs(cfg)
    seeds = (cfg.get("sweep") or {}).get("seeds") or []
    if seeds:
        per_seed = {s: experiment_jobs({**cfg, "seed": int(s)}) for s in seeds}
        for s, sub in per_seed.items():
            jobs[f"table1_seed{s}"] = sub["table1"]
        jobs["sweep_summary"] = make_job(
            "sweep_summary", cfg, **{f"table1_seed{s}": sub["table1"] for s, sub in per_seed.items()})
    sensitivity_jobs(cfg, jobs)
    completion_jobs(cfg, jobs)
    return jobs


def completion_jobs(cfg: dict, jobs: dict[str, Job]) -> None:
    """Add the completion study to ``jobs`` when ``completion.seeds`` lists seeds: per seed and
    per perturbation of ``completion.perturb_ulp`` (``gs.init_perturb_ulp``) the chain up to the
    second Splat-RL rollout, and ``completion_summary`` over them. A run with the config's own
    seed and perturbation shares every key with the main experiment."""
    from splatrl.stages.completion_summary import run_role

    comp = cfg.get("completion") or {}
    seeds, ulps = comp.get("seeds") or [], comp.get("perturb_ulp") or []
    if not seeds:
        return
    roles: dict[str, Job] = {}
    for seed in seeds:
        for ulp in ulps:
            sub = experiment_jobs(config.deep_update(cfg, {"seed": int(seed), "gs": {"init_perturb_ulp": int(ulp)}}))
            roles[run_role("gs", seed, ulp)] = sub["coarse_gs"]
            roles[run_role("rollout1", seed, ulp)] = sub["rollout_splatrl_1"]
            roles[run_role("rollout2", seed, ulp)] = sub["rollout_splatrl_2"]
    jobs["completion_summary"] = make_job("completion_summary", cfg, **roles)


SENSITIVITY_RESERVED = ("sweep", "sensitivity", "seed")
"""Top-level keys a sensitivity setting may not overlay (they define the study itself)."""


def setting_config(cfg: dict, name: str, overlay: dict) -> dict:
    """The config of sensitivity setting ``name``: ``overlay`` merged onto ``cfg``, validated, with
    errors naming ``sensitivity.settings.<name>``."""
    if not isinstance(overlay, dict):
        raise ConfigError(f"config key 'sensitivity.settings.{name}': must be a mapping (a config overlay), "
                          f"got {overlay!r}")  # fmt: skip
    bad = [k for k in overlay if k in SENSITIVITY_RESERVED]
    if bad:
        raise ConfigError(f"config key 'sensitivity.settings.{name}.{bad[0]}': a setting may not change "
                          f"{', '.join(SENSITIVITY_RESERVED)} (they define the study)")  # fmt: skip
    merged = config.deep_update(cfg, overlay)
    try:
        validate(merged)
    except ConfigError as e:
        raise ConfigError(f"sensitivity setting {name!r}: {e}") from e
    return merged


def sensitivity_jobs(cfg: dict, jobs: dict[str, Job]) -> None:
    """Add the sensitivity study to ``jobs`` when ``sensitivity.settings`` is not empty: per
    setting ``<name>`` the job ``mechanism_<name>``, per setting of ``sensitivity.run`` (None: all)
    the experiment at each of ``sensitivity.seeds`` (``table1_<name>_seed<s>``), and
    ``sensitivity_summary`` over them.
    Jobs a setting does not change share their keys with the base experiment and other settings."""
    sens = cfg.get("sensitivity") or {}
    settings = sens.get("settings") or {}
    if not settings:
        return
    run = sens.get("run")
    names = list(settings) if run is None else list(run)
    unknown = [n for n in names if n not in settings]
    if unknown:
        raise ConfigError(f"config key 'sensitivity.run': {unknown[0]!r} is not a setting; settings: "
                          f"{', '.join(settings)}")  # fmt: skip
    seeds = [int(s) for s in (sens.get("seeds") or [cfg["seed"]])]
    roles: dict[str, Job] = {}
    for name, overlay in settings.items():  # the mechanism number of every setting (geometry only, cheap)
        scfg = setting_config(cfg, name, overlay)
        jobs[f"mechanism_{name}"] = roles[f"mechanism_{name}"] = make_job(
            "mechanism", scfg, target=make_job("target", scfg))
        if name in names:  # the experiment only for the settings that run
            for seed in seeds:
                table = experiment_jobs({**scfg, "seed": seed})["table1"]
                jobs[f"table1_{name}_seed{seed}"] = roles[f"table1_{name}_seed{seed}"] = table
    jobs["sensitivity_summary"] = make_job(
        "sensitivity_summary", cfg, {"settings": settings, "run": names, "seeds": seeds}, **roles)


def experiment_jobs(cfg: dict) -> dict[str, Job]:
    """The coarse chain, the experiment and its evaluation at ``cfg["seed"]``."""
    jobs: dict[str, Job] = {}
    jobs["target"] = make_job("target", cfg)
    jobs["dataset"] = make_job("dataset", cfg, target=jobs["target"])
    jobs["coarse_gs"] = make_job("coarse_gs", cfg, dataset=jobs["dataset"])
    jobs["psnr_grid"] = make_job(
        "psnr_grid", cfg, gs=jobs["coarse_gs"], target=jobs["target"], dataset=jobs["dataset"]
    )
    jobs["reward_model"] = make_job("reward_model", cfg, psnr_grid=jobs["psnr_grid"])
    experiment(cfg, jobs)
    return jobs


def experiment(cfg: dict, jobs: dict[str, Job]) -> None:
    """Add the paper's experiment to ``jobs`` (which holds the coarse chain): both policies, their
    rollouts and the random control, the refined models, and the second Splat-RL iteration."""
    common = {"target": jobs["target"], "dataset": jobs["dataset"]}
    jobs["train_policy_splatrl_1"] = make_job("train_policy", cfg, {"kind": "splatrl", "iteration": 1},
                                              reward_model=jobs["reward_model"])
    jobs["train_policy_coverage"] = make_job("train_policy", cfg, {"kind": "coverage", "iteration": 1},
                                             dataset=jobs["dataset"])
    jobs["rollout_splatrl_1"] = make_job("rollout", cfg, {"kind": "splatrl", "iteration": 1},
                                         policy=jobs["train_policy_splatrl_1"], gs=jobs["coarse_gs"],
                                         reward_model=jobs["reward_model"], **common)
    jobs["rollout_coverage"] = make_job("rollout", cfg, {"kind": "coverage", "iteration": 1},
                                        policy=jobs["train_policy_coverage"], gs=jobs["coarse_gs"], **common)
    # Geometry-aware Splat-RL (beyond the paper): the same PPO, dynamics, start, budget and seed on the
    # reward map of the coarse model's geometric error grid (splatrl.reward.geo).
    jobs["reward_model_geo"] = make_job("reward_model", cfg, {"field": "geometry"}, psnr_grid=jobs["psnr_grid"])
    geo = {"kind": "splatrl", "iteration": 1, "reward": "geometry"}
    jobs["train_policy_splatrl_geo"] = make_job("train_policy", cfg, geo, reward_model=jobs["reward_model_geo"])
    jobs["rollout_splatrl_geo"] = make_job("rollout", cfg, geo, policy=jobs["train_policy_splatrl_geo"],
                                           gs=jobs["coarse_gs"], reward_model=jobs["reward_model_geo"], **common)
    jobs["control_random"] = make_job("control", cfg, {"kind": "random"}, gs=jobs["coarse_gs"], **common)
    # Upper reference: the 31 best lit, mutually novel views by the coarse model's measured reward.
    jobs["control_oracle"] = make_job("control", cfg, {"kind": "oracle"}, gs=jobs["coarse_gs"],
                                      psnr_grid=jobs["psnr_grid"], **common)
    refine_models(cfg, jobs)  # every model whose capture sets exist now (iteration 1's and the controls')
    # Second Splat-RL iteration: the error map of splatrl-31, a policy on it, a rollout that goes on.
    jobs["psnr_grid_splatrl_31"] = make_job("psnr_grid", cfg, gs=jobs["refine_splatrl_31"], **common)
    jobs["reward_model_splatrl_31"] = make_job("reward_model", cfg, psnr_grid=jobs["psnr_grid_splatrl_31"])
    warm = {"init_policy": jobs["train_policy_splatrl_1"]} if _get(cfg, "iteration2.warm_start") else {}
    variant2 = {"kind": "splatrl", "iteration": 2}
    if _get(cfg, "iteration2.start") == "continue":  # episodes start where the first rollout ended
        variant2["start"] = "continue"
    if _get(cfg, "iteration2.prior_views") or "start" in variant2:  # iteration 1's views already taken
        warm["previous"] = jobs["rollout_splatrl_1"]
    jobs["train_policy_splatrl_2"] = make_job("train_policy", cfg, variant2,
                                              reward_model=jobs["reward_model_splatrl_31"], **warm)
    jobs["rollout_splatrl_2"] = make_job("rollout", cfg, {"kind": "splatrl", "iteration": 2},
                                         policy=jobs["train_policy_splatrl_2"], gs=jobs["refine_splatrl_31"],
                                         reward_model=jobs["reward_model_splatrl_31"],
                                         previous=jobs["rollout_splatrl_1"], **common)
    refine_models(cfg, jobs)  # the models that need the second iteration's captures
    # Per-direction PSNR of every refined model on the same lattice (Fig. 7).
    for name, m in MODELS.items():
        if m.psnr_grid and m.kind == "refined" and f"psnr_grid_{name}" not in jobs:
            jobs[f"psnr_grid_{name}"] = make_job("psnr_grid", cfg, gs=jobs[f"refine_{name}"], **common)
    evaluation(cfg, jobs)


def refine_models(cfg: dict, jobs: dict[str, Job]) -> None:
    """Add ``refine_<name>`` for every refined model of :data:`splatrl.design.MODELS` whose capture
    sources are all planned and that is not planned yet: the coarse set plus its captures."""
    for name, m in MODELS.items():
        if m.kind == "refined" and f"refine_{name}" not in jobs and all(c in jobs for c in m.captures):
            jobs[f"refine_{name}"] = make_job("refine", cfg, {"name": m.refine_name}, dataset=jobs["dataset"],
                                              **{role: jobs[c] for role, c in capture_roles(m).items()})  # fmt: skip


def evaluation(cfg: dict, jobs: dict[str, Job]) -> None:
    """Add the evaluation to ``jobs``: a TSDF mesh and metrics per model of
    :data:`splatrl.design.MODELS` (the ground-truth floor's from the ray tracer's depth), Table 1
    and the figures."""
    common = {"target": jobs["target"], "dataset": jobs["dataset"]}
    gs = {n: jobs["coarse_gs" if m.kind == "coarse" else f"refine_{n}"] for n, m in gs_models().items()}
    grids = {n: jobs["psnr_grid" if m.kind == "coarse" else f"psnr_grid_{n}"] for n, m in MODELS.items() if m.psnr_grid}
    for n, m in MODELS.items():
        if m.kind == "floor":
            jobs[f"mesh_{n}"] = make_job("mesh", cfg, **common)
            jobs[f"metrics_{n}"] = make_job("metrics", cfg, mesh=jobs[f"mesh_{n}"], **common)
        else:
            jobs[f"mesh_{n}"] = make_job("mesh", cfg, gs=gs[n], **common)
            jobs[f"metrics_{n}"] = make_job("metrics", cfg, mesh=jobs[f"mesh_{n}"], gs=gs[n], **common)
    rollouts = {r: jobs[r] for r in rollout_roles()}
    jobs["table1"] = make_job(
        "table1", cfg, **common, **rollouts,
        **{f"metrics_{n}": jobs[f"metrics_{n}"] for n in table1_models()},
        **{f"gs_{n}": gs[n] for n, m in MODELS.items() if m.fig8},
    )  # fmt: skip
    jobs["figures"] = make_job("figures", cfg, dataset=jobs["dataset"], **rollouts,
                               **{f"psnr_grid_{n}": g for n, g in grids.items()})


def all_jobs(jobs: dict[str, Job]) -> dict[tuple[str, str], Job]:
    """Every job reachable from ``jobs`` (inputs included), by (stage, key)."""
    out: dict[tuple[str, str], Job] = {}
    stack = list(jobs.values())
    while stack:
        j = stack.pop()
        if (j.stage, j.key) not in out:
            out[(j.stage, j.key)] = j
            stack.extend(j.inputs.values())
    return out


def ordered(job: Job) -> list[Job]:
    """``job`` and its upstream jobs in dependency order (each once)."""
    seen: dict[tuple[str, str], Job] = {}

    def visit(j: Job):
        for dep in j.inputs.values():
            visit(dep)
        seen.setdefault((j.stage, j.key), j)

    visit(job)
    return list(seen.values())


def damaged_folders(jobs, results: Path, deep: bool = False) -> list[tuple[Path, str]]:
    """(folder, state) of every job in ``jobs`` whose folder exists but is not a complete stage
    folder (:func:`splatrl.core.stagefiles.stage_state`; ``deep=False`` compares sizes only, fast
    enough for every Snakemake start)."""
    from splatrl.core.stagefiles import stage_state

    out = []
    for job in jobs:
        path = job.path(results)
        if path.exists():
            state = stage_state(path, deep)
            if state != "complete":
                out.append((path, state))
    return out


TMP_PREFIX = ".tmp-"
SCRATCH_PREFIX = ".ckpt-"


def scratch_path(out: Path) -> Path:
    """The scratch (checkpoint) folder of the job whose output folder is ``out``:
    ``results/<stage>/.ckpt-<key>/``. Unlike the temporary folder it survives a failed or killed
    job, so a rerun can resume; it is removed when the job completes."""
    out = Path(out)
    return out.parent / f"{SCRATCH_PREFIX}{out.name}"


def _tmp_name(key: str) -> str:
    """This process's temporary folder name for ``key``: ``.tmp-<key>-<host>-<pid>``."""
    return f"{TMP_PREFIX}{key}-{socket.gethostname()}-{os.getpid()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def clean_stale_tmp(stage_dir: Path) -> list[Path]:
    """Remove the temporary folders in ``stage_dir`` (``results/<stage>``) left by dead jobs.

    A folder ``.tmp-<key>-<host>-<pid>`` is stale when ``host`` is this machine and no process
    ``pid`` is alive (a job killed by SIGKILL, power loss, ...); folders of other hosts (a shared
    file system) and of running processes are kept. Names of older versions (``.tmp-<key>-<pid>``)
    count as this host's. Returns the removed folders.
    """
    removed = []
    host = socket.gethostname()
    for d in Path(stage_dir).glob(f"{TMP_PREFIX}*"):
        rest = d.name[len(TMP_PREFIX):]
        key, _, owner = rest.partition("-")
        owner_host, _, pid = owner.rpartition("-")
        if not pid.isdigit() or (owner_host and owner_host != host) or int(pid) == os.getpid():
            continue
        if not _pid_alive(int(pid)):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


class _TermAsExit:
    """While active (main thread only), SIGTERM/SIGHUP raise SystemExit, so ``finally`` blocks
    run and a terminated job removes its temporary folder like a failing one."""

    SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s)

    def __enter__(self):
        self.old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self.old[sig] = signal.signal(sig, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        raise SystemExit(128 + signum)

    def __exit__(self, *exc):
        for sig, handler in self.old.items():
            signal.signal(sig, handler)
        return False


def run_spec(spec: dict) -> Path:
    """Run one job from its spec (see :meth:`Job.spec`): fill a temporary folder, rename into place.

    * An existing output folder is kept when :func:`verify_stage_folder` accepts it; an incomplete
      or altered one raises :class:`~splatrl.core.stagefiles.StageFileError` naming the file.
    * Input folders are verified before the stage starts (the error names the file and its stage).
    * Temporary folders of dead jobs of this stage are removed first (:func:`clean_stale_tmp`).
    * A failing, interrupted (Ctrl-C) or terminated (SIGTERM) stage leaves no folder at the key's
      path and removes its temporary folder; after SIGKILL the next run of the stage removes it.
    * The stage's wall time goes to ``timings.json``; ``stage.json`` records stage, key, config,
      inputs (as ``<stage>/<key>``), source digest and the manifest, identical across runs.
    * When another runner finished the same key first, this one's folder is dropped (both are
      the same job) and the finished folder is returned.
    * A stage whose ``run`` takes a ``scratch`` keyword gets the job's scratch folder
      (:func:`scratch_path`, ``results/<stage>/.ckpt-<key>/``) for checkpoints. It is kept when the
      job fails or is killed, so the rerun resumes from it, and removed once the job is complete.
      It is not part of the key and never listed in ``stage.json``.
    """
    stage = STAGES[spec["stage"]]
    out = Path(spec["out"])
    scratch = scratch_path(out)
    if out.exists():
        verify_stage_folder(out)
        shutil.rmtree(scratch, ignore_errors=True)  # left by a runner that lost the race
        return out
    for role, p in spec["inputs"].items():
        if not Path(p).is_dir():
            raise FileNotFoundError(f"stage {stage.name}: input '{role}' folder {p} does not exist; run that stage first")
        verify_stage_folder(Path(p))
    out.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_tmp(out.parent)
    tmp = out.parent / _tmp_name(out.name)
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    t0 = time.perf_counter()
    try:
        with _TermAsExit():
            kwargs = {}
            if stage.takes_scratch:
                scratch.mkdir(exist_ok=True)
                kwargs["scratch"] = scratch
            stage.func(spec["cfg"], {r: Path(p) for r, p in spec["inputs"].items()}, tmp, **kwargs)
            write_timings(tmp, {"stage_wall_s": time.perf_counter() - t0})
            record = {
                "stage": stage.name,
                "key": spec["key"],
                "cfg": spec["cfg"],
                "inputs": {r: f"{Path(p).parent.name}/{Path(p).name}" for r, p in sorted(spec["inputs"].items())},
                "source_digest": source_digest(stage.module),
                "python": sys.version.split()[0],
                "splatrl": splatrl.__version__,
                "manifest": manifest(tmp),
            }
            (tmp / STAGE_FILE).write_text(json.dumps(record, indent=2, sort_keys=True))
            try:
                os.replace(tmp, out)
            except OSError:
                if not out.exists():
                    raise
                # Another runner of the same job finished first (rename onto a non-empty folder
                # fails); its folder holds the same results.
                shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(scratch, ignore_errors=True)  # the job is complete: its checkpoints are spent
    return out
