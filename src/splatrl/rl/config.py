"""Typed configuration of policy training and evaluation rollouts (config sections ``ppo`` and
``rollout``). The paper gives no PPO hyperparameters; config/config.yaml takes Stable-Baselines3's
PPO defaults where they fit an event-based sMDP of ~100 decisions per episode, and each choice is
explained on its field."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from splatrl.config import Section


@dataclass(frozen=True)
class PPOConfig(Section):
    """sMDP PPO settings shared by every policy (``train_policy`` reads them all)."""

    section: ClassVar[str] = "ppo"

    total_timesteps: int
    """Environment decisions per training run (all envs together)."""
    n_envs: int
    """Copies of the env stepped together (DummyVecEnv, one process: the env is cheaper than IPC)."""
    n_steps: int
    """Decisions per env per rollout; n_envs · n_steps = 2048, SB3's default rollout size."""
    batch_size: int
    n_epochs: int
    learning_rate: float
    gae_lambda: float
    clip_range: float
    ent_coef: float
    vf_coef: float
    max_grad_norm: float
    beta: float
    """sMDP discount rate β [1/s] of γ_t = exp(−β τ_t) (paper eq. 8: 1e-4)."""
    net_arch: tuple[int, ...]
    """Hidden layers of the actor and of the critic (separate networks, tanh, SB3's MlpPolicy)."""
    eval_episodes: int
    """Evaluation episodes from random initial states after training (policy and random policy)."""
    eval_seed: int
    """Seed of the evaluation episodes' initial states (the same for every policy)."""
    threads: int
    """torch's and numpy's BLAS threads for the PPO update (small MLPs: one thread is fastest on a
    busy 2-core machine)."""
    implementation: str
    """How PPO's arithmetic runs: ``numpy`` (:mod:`splatrl.rl.fused`: the same algorithm and
    settings as SB3's PPO written out in numpy, equal to it in distribution,
    ``docs/results/ppo_equivalence/``) or ``sb3`` (SB3's own arithmetic, bit for bit: the
    reference the equivalence study compares with)."""
    checkpoint_interval: int
    """Timesteps between checkpoints of the training state (at rollout boundaries) into the job's
    scratch folder, from which a rerun of a killed job resumes (0: none). It does not change the
    result (a resumed run ends with the same weights on CPU), but it is part of the job key."""


@dataclass(frozen=True)
class RolloutConfig(Section):
    """The deterministic evaluation episode whose captures refine the GS model."""

    section: ClassVar[str] = "rollout"

    extra_orbits: float
    """Evaluation rule when a policy has not used its budget by the env's time limit (the same
    for every policy): the episode goes on for up to this many more orbits with the policy's own
    manoeuvres and coasts, and its capture command forced on at each decision, so a valid, novel
    view is taken whenever one comes; such captures are counted as ``forced`` in the outputs."""
    completion_actions: str
    """The policy's actions during the completion rule's extra orbits: ``deterministic`` (the mean
    action, as before the time limit) or ``sampled`` (drawn from the policy's own action
    distribution, seeded by the config's ``seed``): still the policy's control, but a mean action
    that circles views already taken can leave that loop."""
    dense_dt_s: float
    """Sampling interval [s] of the written trajectory (trajectory.csv)."""
    shortfall: str
    """What a rollout does when even the completion rule leaves it short of the budget: ``record``
    (config/config.yaml's choice: it writes the captures it got, never padded, records ``shortfall`` = budget −
    captures in metrics.json and warns; Table 1 marks the row with its real image count, and a
    sweep leaves that seed out of the row's paired comparisons and lists it apart) or ``fail``
    (the stage fails and says why). config/config.yaml records because a run that stops after its
    expensive stages gives its user nothing, while a marked row is measured and visible."""
