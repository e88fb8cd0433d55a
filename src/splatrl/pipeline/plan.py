"""The experiment's design, top to bottom: which jobs one config plans.

:func:`plan` is the entry (Snakemake's ``workflow/rules/common.smk`` and the ``splatrl`` CLI both
call it): the experiment at the config's seed (:func:`experiment_jobs`: the coarse chain, then a
loop over the rows of :mod:`splatrl.design`: every capture source of
:data:`~splatrl.design.CAPTURE_SOURCES` with the grid and reward model it learns on, every refined
model of :data:`~splatrl.design.MODELS` once its capture sets are planned, then meshes, metrics,
Table 1 and the figures), then the seed sweep, the sensitivity study and the completion study when
the config asks for them. No job of the experiment is named here: the names follow the rows.
"""

from __future__ import annotations

from splatrl import config
from splatrl.config import ConfigError
from splatrl.core.variants import (ControlVariant, RefineVariant, RewardModelVariant, RolloutVariant,
                                   TrainPolicyVariant)
from splatrl.design import (CAPTURE_SOURCES, COARSE, MODELS, REWARD_FIELDS, CaptureSource, Control, Model,
                            capture_roles, gs_models, rollout_roles, table1_models)
from splatrl.pipeline.keys import Job, all_jobs, config_value, make_job, one_source_state
from splatrl.pipeline.registry import STAGES
from splatrl.validation import load_config, validate  # noqa: F401  (the one config check, re-exported)


def plan(cfg: dict) -> dict[str, Job]:
    """Every job by name (a name is a stage, or stage + variant for repeated stages): the
    experiment at ``cfg["seed"]``, then the studies the config asks for: the seed sweep
    (:func:`sweep_jobs`), the sensitivity study (:func:`sensitivity_jobs`) and the completion
    study (:func:`completion_jobs`). The sources' digests are read once for the whole plan."""
    with one_source_state():
        jobs = experiment_jobs(cfg)
        sweep_jobs(cfg, jobs)
        sensitivity_jobs(cfg, jobs)
        completion_jobs(cfg, jobs)
    return jobs


def experiment_jobs(cfg: dict) -> dict[str, Job]:
    """The coarse chain, the experiment and its evaluation at ``cfg["seed"]``."""
    jobs: dict[str, Job] = {}
    jobs["target"] = make_job("target", cfg)
    jobs["dataset"] = make_job("dataset", cfg, target=jobs["target"])
    jobs["coarse_gs"] = make_job("coarse_gs", cfg, dataset=jobs["dataset"])
    # the lattice's ground truth, traced once for every PSNR grid (and geometric grid) on it
    jobs["lattice_gt"] = make_job("lattice_gt", cfg, target=jobs["target"], dataset=jobs["dataset"])
    grid_job(cfg, jobs, COARSE)  # the coarse model's PSNR grid: the first reward models' and the oracle's
    experiment(cfg, jobs)
    return jobs


def experiment(cfg: dict, jobs: dict[str, Job]) -> None:
    """Add the experiment's rows to ``jobs`` (which holds the coarse chain): a loop that plans every
    capture source of :data:`splatrl.design.CAPTURE_SOURCES` whose model and continued source are
    planned and every refined model of :data:`splatrl.design.MODELS` whose capture sets are, until
    all are (a later iteration's policy needs the model refined on the earlier one's captures);
    then a PSNR grid per model that asks for one, and the evaluation."""
    sources = dict(CAPTURE_SOURCES)
    models = {n: m for n, m in MODELS.items() if m.kind == "refined"}
    while sources or models:
        ready = [s for s in sources.values() if _source_ready(s, jobs)]
        for s in ready:
            plan_source(cfg, jobs, s)
            del sources[s.job]
        built = [m for m in models.values() if all(c in jobs for c in m.captures)]
        for m in built:
            jobs[f"refine_{m.name}"] = refine_job(cfg, jobs, m)
            del models[m.name]
        if not ready and not built:
            raise ValueError(f"splatrl.design: capture sources {sorted(sources)} and models {sorted(models)} "
                             "wait on each other or on rows that do not exist")  # fmt: skip
    for name, m in MODELS.items():  # per-direction PSNR of every model that asks (Fig. 7)
        if m.psnr_grid:
            grid_job(cfg, jobs, name)
    evaluation(cfg, jobs)


def gs_job_name(model: str) -> str:
    """The job of a model's GS folder: ``coarse_gs`` or ``refine_<model>``."""
    return "coarse_gs" if MODELS[model].kind == "coarse" else f"refine_{model}"


def grid_job(cfg: dict, jobs: dict[str, Job], model: str, stage: str = "psnr_grid") -> Job:
    """The grid job of ``stage`` on ``model``'s GS model (``psnr_grid``, ``psnr_grid_<model>``),
    planned once. A grid stage reads the model (role ``gs``) and those of the lattice's ground truth,
    the target and the dataset that its registry entry has roles for."""
    name = stage if model == COARSE else f"{stage}_{model}"
    if name not in jobs:
        beside = {r: jobs[r] for r in ("target", "dataset", "lattice_gt") if STAGES[stage].allows(r)}
        jobs[name] = make_job(stage, cfg, gs=jobs[gs_job_name(model)], **beside)
    return jobs[name]


def reward_model_job(cfg: dict, jobs: dict[str, Job], field: str, model: str) -> Job:
    """The reward model of ``field`` (:data:`splatrl.design.REWARD_FIELDS`) on ``model``'s grid
    (``reward_model``, ``reward_model_<model>``, ``reward_model_<suffix>``), planned once."""
    f = REWARD_FIELDS[field]
    name = "_".join(["reward_model", *([model] if model != COARSE else []), *([f.suffix] if f.suffix else [])])
    if name not in jobs:
        variant = RewardModelVariant(field).as_dict() or None
        jobs[name] = make_job("reward_model", cfg, variant, **{f.stage: grid_job(cfg, jobs, model, f.stage)})
    return jobs[name]


def _source_ready(s: CaptureSource, jobs: dict[str, Job]) -> bool:
    """Whether a capture source's model and the source it continues are planned."""
    cont = getattr(s.make, "continues", None)
    return gs_job_name(s.make.model) in jobs and (cont is None or cont in jobs)


def plan_source(cfg: dict, jobs: dict[str, Job], s: CaptureSource) -> None:
    """Add the jobs of capture source ``s``: a control's selection (``control_<name>``), or a
    policy's reward model (Splat-RL), training (``train_policy_<name>``) and rollout (``rollout_<name>``).
    A policy that continues another starts from its rollout's end with its views (``previous``),
    warm-started from its policy when ``iteration2.warm_start``."""
    common = {"target": jobs["target"], "dataset": jobs["dataset"]}
    gs = jobs[gs_job_name(s.make.model)]
    if isinstance(s.make, Control):
        grid = {s.make.grid: grid_job(cfg, jobs, s.make.model, s.make.grid)} if s.make.grid else {}
        jobs[s.job] = make_job("control", cfg, ControlVariant(s.make.rule).as_dict(), gs=gs, **grid, **common)
        return
    p = s.make
    objective = ({"reward_model": reward_model_job(cfg, jobs, p.reward, p.model)} if p.kind == "splatrl"
                 else {"dataset": jobs["dataset"]})  # fmt: skip
    train_inputs, start, previous = dict(objective), "random", {}
    if p.continues:
        prev = CAPTURE_SOURCES[p.continues]
        previous = {"previous": jobs[p.continues]}
        if config_value(cfg, "iteration2.warm_start"):
            train_inputs["init_policy"] = jobs[f"train_policy_{prev.name}"]
        if config_value(cfg, "iteration2.start") == "continue":  # episodes start where the earlier rollout ended
            start = "continue"
        if config_value(cfg, "iteration2.prior_views") or start == "continue":  # its views already taken
            train_inputs.update(previous)
    train = TrainPolicyVariant(p.kind, p.iteration, p.reward, start)
    jobs[f"train_policy_{s.name}"] = make_job("train_policy", cfg, train.as_dict(), **train_inputs)
    roll = RolloutVariant(p.kind, p.iteration, p.reward)
    reward = {k: v for k, v in objective.items() if k == "reward_model"}
    jobs[s.job] = make_job("rollout", cfg, roll.as_dict(), policy=jobs[f"train_policy_{s.name}"], gs=gs,
                           **reward, **previous, **common)  # fmt: skip


def refine_job(cfg: dict, jobs: dict[str, Job], m: Model) -> Job:
    """The refine job of model ``m``: the coarse set plus its capture sets (``captures_1``, ...)."""
    return make_job("refine", cfg, RefineVariant(m.refine_name).as_dict(), dataset=jobs["dataset"],
                    **{role: jobs[c] for role, c in capture_roles(m).items()})


def evaluation(cfg: dict, jobs: dict[str, Job]) -> None:
    """Add the evaluation to ``jobs``: a TSDF mesh and metrics per model of
    :data:`splatrl.design.MODELS` (the ground-truth floor's from the ray tracer's depth), Table 1
    and the figures."""
    common = {"target": jobs["target"], "dataset": jobs["dataset"]}
    gs = {n: jobs[gs_job_name(n)] for n in gs_models()}
    grids = {n: grid_job(cfg, jobs, n) for n, m in MODELS.items() if m.psnr_grid}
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



def plan_dot(jobs: dict[str, Job]) -> str:
    """The job graph of a plan in Graphviz's DOT language, each node labelled with its job's name
    (``refine_splatrl_62``; a job without one, e.g. a sweep seed's, with its stage) and key, each
    edge with its input role: the DAG of ``snakemake --dag``, whose nodes name only the rule
    (``refine_job``) and the key (``splatrl plan --dot | dot -Tsvg > dag.svg``)."""
    names = {(j.stage, j.key): n for n, j in reversed(list(jobs.items()))}  # the first name of a shared job
    every = all_jobs(jobs)
    node = {k: f"n{i}" for i, k in enumerate(sorted(every))}
    lines = ["digraph plan {", '  rankdir=LR; node [shape=box, style=rounded, fontname="sans"];']
    for k in sorted(every):
        lines.append(f'  {node[k]} [label="{names.get(k, k[0])}\\n{k[1]}"];')
    for k, j in sorted(every.items()):
        for role, dep in sorted(j.inputs.items()):
            lines.append(f'  {node[(dep.stage, dep.key)]} -> {node[k]} [label="{role}", fontsize=8];')
    return "\n".join(lines + ["}"]) + "\n"


def sweep_jobs(cfg: dict, jobs: dict[str, Job]) -> None:
    """Add the seed sweep to ``jobs`` when ``sweep.seeds`` lists seeds: the experiment at each of
    them (``table1_seed<s>``) and their statistics (``sweep_summary``)."""
    seeds = (cfg.get("sweep") or {}).get("seeds") or []
    if not seeds:
        return
    per_seed = {s: experiment_jobs({**cfg, "seed": int(s)}) for s in seeds}
    for s, sub in per_seed.items():
        jobs[f"table1_seed{s}"] = sub["table1"]
    jobs["sweep_summary"] = make_job(
        "sweep_summary", cfg, **{f"table1_seed{s}": sub["table1"] for s, sub in per_seed.items()})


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

