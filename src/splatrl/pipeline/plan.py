"""The experiment's design, top to bottom: which jobs one config plans.

:func:`plan` is the entry (Snakemake's ``workflow/rules/common.smk`` and the ``splatrl`` CLI both
call it): the experiment at the config's seed (:func:`experiment_jobs`: the coarse chain, both
policies and the geometry-aware one, the controls, the refined models of
:data:`splatrl.design.MODELS`, the second Splat-RL iteration, meshes, metrics, Table 1 and the
figures), then the seed sweep, the sensitivity study and the completion study when the config asks
for them. The models, capture sets and comparisons themselves are data in :mod:`splatrl.design`.
"""

from __future__ import annotations

from splatrl import config
from splatrl.config import ConfigError
from splatrl.design import MODELS, capture_roles, gs_models, rollout_roles, table1_models
from splatrl.pipeline.keys import Job, config_value, make_job, one_source_state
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
    jobs["psnr_grid"] = make_job(
        "psnr_grid", cfg, gs=jobs["coarse_gs"], target=jobs["target"], dataset=jobs["dataset"],
        lattice_gt=jobs["lattice_gt"],
    )
    jobs["reward_model"] = make_job("reward_model", cfg, psnr_grid=jobs["psnr_grid"])
    experiment(cfg, jobs)
    return jobs


def experiment(cfg: dict, jobs: dict[str, Job]) -> None:
    """Add the paper's experiment to ``jobs`` (which holds the coarse chain): both policies, their
    rollouts and the random control, the refined models, and the second Splat-RL iteration."""
    common = {"target": jobs["target"], "dataset": jobs["dataset"]}
    grid = {**common, "lattice_gt": jobs["lattice_gt"]}  # what a PSNR grid reads beside its model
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
    jobs["psnr_grid_splatrl_31"] = make_job("psnr_grid", cfg, gs=jobs["refine_splatrl_31"], **grid)
    jobs["reward_model_splatrl_31"] = make_job("reward_model", cfg, psnr_grid=jobs["psnr_grid_splatrl_31"])
    warm = {"init_policy": jobs["train_policy_splatrl_1"]} if config_value(cfg, "iteration2.warm_start") else {}
    variant2 = {"kind": "splatrl", "iteration": 2}
    if config_value(cfg, "iteration2.start") == "continue":  # episodes start where the first rollout ended
        variant2["start"] = "continue"
    if config_value(cfg, "iteration2.prior_views") or "start" in variant2:  # iteration 1's views already taken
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
            jobs[f"psnr_grid_{name}"] = make_job("psnr_grid", cfg, gs=jobs[f"refine_{name}"], **grid)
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

