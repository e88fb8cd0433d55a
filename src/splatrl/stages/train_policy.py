"""Stage ``train_policy``: sMDP PPO for one policy kind (``variant["kind"]``: "splatrl" or
"coverage"), the same dynamics, initial-state domain, budget, PPO settings, network, timesteps and
seed for both; only the objective differs.

Inputs: ``reward_model`` (Splat-RL: the Sun-conditioned SH map it observes and is rewarded by) or
``dataset`` (coverage: the waypoints its coarse training views already inspect); optional
``init_policy`` (a ``train_policy`` folder to warm-start from, the second Splat-RL iteration).
Outputs: ``policy.zip`` (SB3), ``train_curve.csv`` (:data:`splatrl.rl.train.CURVE_COLUMNS` per
rollout), ``tensorboard/``, ``train_curve.png``, ``metrics.json`` (evaluation of the policy and of
the random policy over the same episodes; coverage: final inspected fraction against the largest
reachable one), ``timings.json``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from splatrl.core.io import write_json, write_timings
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.core.variants import TrainPolicyVariant
from splatrl.rl.config import PPOConfig
from splatrl.rl.train import POLICY_CURVE_FILE, POLICY_FILE, evaluate, policy_env_factory, random_policy, reachable_waypoints, save_policy, train_policy


def run(cfg: dict, inputs: dict[str, Path], out: Path, scratch: Path | None = None) -> None:
    """Stage train_policy; ``scratch`` is the job's checkpoint folder (every
    ``ppo.checkpoint_interval`` timesteps; a rerun resumes from it), None for no checkpoints."""
    from splatrl.plots.rl import plot_training_curve

    variant = TrainPolicyVariant.from_cfg(cfg)
    kind = variant.kind
    need = "reward_model" if kind == "splatrl" else "dataset"
    if need not in inputs:
        raise KeyError(f"train_policy[{kind}] needs input '{need}', got {sorted(inputs)}")
    pcfg = PPOConfig.from_dict(cfg["ppo"])
    seed = int(cfg["seed"])
    make_env = policy_env_factory(cfg, kind, inputs)
    init = Path(inputs["init_policy"]) / POLICY_FILE if "init_policy" in inputs else None
    out = Path(out)
    model, curve, wall = train_policy(make_env, pcfg, seed, tensorboard_dir=out / "tensorboard", init_from=init,
                                      checkpoint_dir=scratch)
    save_policy(model, out / POLICY_FILE)
    curve.drop(columns=["wall_s"]).to_csv(out / POLICY_CURVE_FILE, index=False, float_format="%.6g")
    env = make_env()
    doc = {
        "kind": kind, "iteration": variant.iteration, "seed": seed,
        "total_timesteps": pcfg.total_timesteps, "warm_start": init is not None,
        "policy": evaluate(env, model, pcfg.eval_episodes, pcfg.eval_seed),
        "random": evaluate(env, random_policy(pcfg.eval_seed), pcfg.eval_episodes, pcfg.eval_seed, deterministic=False),
    }  # fmt: skip
    if "reward" in variant.as_dict():  # e.g. splatrl-geo: the same PPO on another reward field's map
        doc["reward"] = variant.reward
    if kind == "coverage":
        doc["waypoints_initial"] = float(np.mean(env.initial_inspected))
        doc["waypoints_reachable"] = float(np.mean(reachable_waypoints(cfg) | env.initial_inspected))
    write_json(out / METRICS_FILE, doc)
    write_timings(out, {"train_s": wall, "env_steps_per_s": pcfg.total_timesteps / wall})
    plot_training_curve(curve, out / "train_curve.png", title=f"{variant.title} policy (iteration {variant.iteration})")
