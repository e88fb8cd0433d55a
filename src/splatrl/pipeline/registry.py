"""The stage registry: each stage's config reads, input roles and documentation (a key digests
exactly what its stage reads, :mod:`splatrl.pipeline.keys`), and the wall estimates that order the
scheduler's critical path."""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass

from splatrl.design import REWARD_FIELDS, figure_roles, table1_roles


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

    torch: bool = True
    """Whether the stage may import torch. ``False``: the command does not import torch to set its
    threads (about a second of CPU per job: ``benchmarks/job_overhead.py``), and :func:`run_spec`
    fails the job, before its folder is in place, if a process that had not loaded torch loads it
    during the stage."""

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
            torch=False,
        ),
        Stage(
            "dataset",
            reads=("dataset", "orbit", "render", "seed"),
            inputs=("target",),
            doc="ground-truth training images (withheld cone) and the fixed evaluation set",
            torch=False,
        ),
        Stage(
            "coarse_gs",
            reads=("gs", "seed"),
            inputs=("dataset",),
            doc="coarse Gaussian-splatting model trained on the withheld-cone dataset",
        ),
        Stage(
            "lattice_gt",
            reads=("psnr_grid.n_views", "psnr_grid.width", "psnr_grid.height", "render"),
            inputs=("target", "dataset"),
            doc="ground truth of the reward lattice (lit Sun contexts x view directions), ray traced once for every "
                "PSNR and geometric error grid on it",
            torch=False,
        ),
        Stage(
            "psnr_grid",
            reads=("psnr_grid", "geo_grid"),
            inputs=("gs", "target", "dataset", "lattice_gt"),
            doc="PSNR and reward of a GS model over Sun contexts x view directions, and its geometric error grid",
        ),
        Stage(
            "fisher_grid",
            reads=("psnr_grid.n_views", "psnr_grid.width", "psnr_grid.height", "fisher_grid"),
            inputs=("gs", "dataset", "lattice_gt"),
            doc="FisherRF's expected information gain of a GS model over the PSNR grid's lattice (Sun contexts x "
                "view directions), its reward and the training views' Fisher information",
        ),
        Stage(
            "reward_model",
            reads=("reward_model", "seed"),
            inputs=(),
            optional=tuple(sorted({f.stage for f in REWARD_FIELDS.values()})),  # the field's grid stage, one of them
            doc="Sun-conditioned degree-4 SH reward model of one reward field, fit report, polar heatmaps",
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
            unread_by_kind=(("splatrl", ("coverage",)),),
            doc="deterministic 31-capture evaluation episode of a policy, captures rendered in the dataset format",
        ),
        Stage(
            "control",
            reads=("env", "orbit", "render", "seed"),
            inputs=("gs", "target", "dataset"),
            optional=("psnr_grid", "fisher_grid"),
            doc="random-31 / oracle-31 / fisher-greedy-31: 31 lit, mutually novel views without dynamics (random: a "
                "control; oracle: greedy by the coarse model's PSNR-grid reward; fisher-greedy: FisherRF's greedy "
                "information gain; both upper references)",
        ),
        Stage(
            "refine",
            reads=("gs", "refine", "seed"),
            inputs=("dataset", "captures_1"),
            optional=("captures_*",),
            doc="GS model from scratch on the coarse set plus one or more capture sets (captures_1, captures_2, ...)",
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
            torch=False,
        ),
        Stage(
            "table1",
            reads=("coverage",),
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


def critical_path(jobs, est_s: dict[str, float]) -> dict[tuple[str, str], int]:
    """(stage, key) -> estimated seconds from the job's start to the end of the longest chain of
    jobs that (transitively) depend on it, its own estimate included, over ``jobs`` (all jobs of a
    plan, :func:`all_jobs`); ``est_s``: stage -> seconds of one job (``est_s`` of
    ``workflow/stages.yaml``, the one table of per-stage times; 10 for a stage it lacks). Jobs on the critical path get the largest values; Snakemake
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
            memo[k] = est_s.get(j.stage, 10.0) + max((tail(d) for d in dependents.get(k, ())), default=0.0)
        return memo[k]

    return {(j.stage, j.key): int(round(tail(j))) for j in jobs}

