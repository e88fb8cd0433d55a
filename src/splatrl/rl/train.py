"""Training and evaluating the inspection policies with sMDP PPO.

Both policies, Splat-RL and coverage, are trained by :func:`train_policy` with the same dynamics,
initial-state domain, budget, PPO settings, network, timesteps and seed; only the env ``kind``
(and with it the image reward and the observation tail) differs.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from collections import Counter
from collections.abc import Callable, Mapping

import numpy as np
import pandas as pd
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from splatrl.core.guards import check_step
from splatrl.env.config import CoverageConfig
from splatrl.env.coverage import fibonacci_waypoints, initial_coverage_from_views
from splatrl.env.inspection import EVENTS, InspectionEnv, make_inspection_env
from splatrl.env.rollout import run_episode
from splatrl.orbit.sun import in_eclipse, sun_direction_body
from splatrl.rl.config import PPOConfig
from splatrl.render.dataset import load_views
from splatrl.reward.model import REWARD_MAP_FILE, SunSHRewardMap
from splatrl.rl.smdp import SMDPPPO

POLICY_FILE = "policy.zip"  # the SB3 model in a train_policy stage folder
CURVE_COLUMNS = ["timesteps", "episodes", "return", "captures", "delta_v", "orbits", "wall_s",
                 *[f"event_{e}" for e in EVENTS if e]]  # fmt: skip


class EpisodeLog(BaseCallback):
    """Collects finished training episodes (return, successful captures, ΔV [m/s], duration
    [orbits], how they ended) and, at the end of every rollout, appends one row of their means to
    :attr:`rows` (:data:`CURVE_COLUMNS`; the event columns are counts)."""

    def __init__(self, period_s: float):
        super().__init__()
        self.period_s = period_s
        self.rows: list[dict] = []
        self._returns: np.ndarray | None = None
        self._done: list[dict] = []
        self._t0 = time.perf_counter()

    def _on_step(self) -> bool:
        rewards, dones, infos = self.locals["rewards"], self.locals["dones"], self.locals["infos"]
        check_step(self.locals["new_obs"], rewards, self.num_timesteps, "train_policy")  # NaN/Inf stop training
        if self._returns is None:
            self._returns = np.zeros(len(rewards))
        self._returns += rewards
        for i in np.flatnonzero(dones):
            info = infos[i]
            self._done.append({"return": float(self._returns[i]), "captures": info["n_captures"],
                               "delta_v": info["delta_v_used"], "orbits": info["time_s"] / self.period_s,
                               "event": info["event"]})  # fmt: skip
            self._returns[i] = 0.0
        return True

    def _on_rollout_end(self) -> None:
        if not self._done:
            return
        df = pd.DataFrame(self._done)
        counts = Counter(df["event"])
        self.rows.append({
            "timesteps": self.num_timesteps, "episodes": len(df), "return": df["return"].mean(),
            "captures": df["captures"].mean(), "delta_v": df["delta_v"].mean(), "orbits": df["orbits"].mean(),
            "wall_s": time.perf_counter() - self._t0, **{f"event_{e}": counts.get(e, 0) for e in EVENTS if e},
        })  # fmt: skip
        self._done = []

    def curve(self) -> pd.DataFrame:
        return pd.DataFrame(self.rows, columns=CURVE_COLUMNS)


def vec_env(make_env: Callable[[], InspectionEnv], n_envs: int, seed: int) -> DummyVecEnv:
    """``n_envs`` copies of ``make_env()`` in one process, seeded ``seed, seed + 1, ...``."""
    venv = DummyVecEnv([make_env] * n_envs)
    venv.seed(seed)
    return venv


def train_policy(make_env: Callable[[], InspectionEnv], cfg: PPOConfig, seed: int, tensorboard_dir=None,
                 init_from=None, progress_bar: bool = True):
    """Train sMDP PPO on ``make_env`` copies; returns (model, curve DataFrame, wall seconds).

    ``init_from`` (a saved SB3 zip) warm-starts the network weights; the optimiser starts fresh.
    ``seed`` seeds the network, the env copies and SB3's sampling.
    """
    env = vec_env(make_env, cfg.n_envs, seed)
    torch.set_num_threads(cfg.threads)
    model = SMDPPPO(
        "MlpPolicy", env, beta=cfg.beta, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
        learning_rate=cfg.learning_rate, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm, policy_kwargs={"net_arch": list(cfg.net_arch)},
        tensorboard_log=None if tensorboard_dir is None else str(tensorboard_dir), seed=seed, device="cpu", verbose=0,
    )  # fmt: skip
    if init_from is not None:
        model.set_parameters(str(init_from), exact_match=True, device="cpu")
    log = EpisodeLog(period_s=env.envs[0].unwrapped.period_s)
    t0 = time.perf_counter()
    model.learn(cfg.total_timesteps, callback=log, progress_bar=progress_bar, tb_log_name="ppo")
    return model, log.curve(), time.perf_counter() - t0


def random_policy(seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """Uniform random actions in [-1, 1]^5 (the reference every learned policy must beat)."""
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1.0, 1.0, size=5)


def evaluate(env: InspectionEnv, policy, n_episodes: int, seed: int, deterministic: bool = True) -> dict:
    """Statistics of ``n_episodes`` episodes from the env's random initial states (episode i uses
    reset seed ``seed + i``, so every policy meets the same starts).

    Returns a dict: episodes, mean_return, mean_captures, completion_rate (share reaching the
    budget), mean_delta_v [m/s], mean_orbits (duration), events (counts by how episodes ended),
    and for the coverage env mean_final_inspected (fraction of waypoints inspected at the end).
    """
    rows = []
    for i in range(n_episodes):
        res = run_episode(env, policy, seed=seed + i, deterministic=deterministic)
        row = {"return": res.total_reward, "captures": res.n_captures, "delta_v": res.delta_v_used,
               "orbits": float(res.decisions["time_s"].iloc[-1] + res.decisions["tau"].iloc[-1]) / env.period_s,
               "event": res.event}  # fmt: skip
        if hasattr(env, "inspected"):
            row["inspected"] = float(np.mean(env.inspected))
        rows.append(row)
    df = pd.DataFrame(rows)
    out = {
        "episodes": n_episodes, "mean_return": float(df["return"].mean()), "mean_captures": float(df["captures"].mean()),
        "completion_rate": float((df["event"] == "budget").mean()), "mean_delta_v": float(df["delta_v"].mean()),
        "mean_orbits": float(df["orbits"].mean()), "events": {e: int(n) for e, n in sorted(Counter(df["event"]).items())},
    }  # fmt: skip
    if "inspected" in df:
        out["mean_final_inspected"] = float(df["inspected"].mean())
    return out


def reachable_waypoints(env_cfg: Mapping, n_nu: int = 3600) -> np.ndarray:
    """Waypoints that some capture can inspect under the coverage rule: bool [n_waypoints].

    A waypoint n̂ needs a view within ``view_angle`` of n̂ (always available: any direction can be
    flown to within the inspection sphere) and a lit Sun direction s with n̂·s ≥ cos(sun_angle);
    the body-frame Sun directions of the orbit are sampled at ``n_nu`` true anomalies.
    """
    from splatrl.orbit.config import OrbitConfig

    cov = CoverageConfig.from_dict(env_cfg.get("coverage"))
    orbit = OrbitConfig.from_dict(env_cfg.get("orbit"))
    nu = 2 * math.pi * np.arange(n_nu) / n_nu
    lit = ~in_eclipse(nu, orbit.altitude_m, orbit.sun_longitude, orbit.sun_elevation)
    sun = sun_direction_body(nu[lit], orbit.sun_longitude, orbit.sun_elevation)
    normals = fibonacci_waypoints(cov.n_waypoints)
    return (normals @ sun.T >= math.cos(math.radians(cov.sun_angle_deg))).any(axis=1)


def make_env_factory(cfg: Mapping, kind: str, reward_map=None, initial_inspected=None) -> Callable[[], InspectionEnv]:
    """A no-argument constructor of the ``kind`` env from the project config (``env``, ``orbit``,
    ``coverage`` sections); see :func:`splatrl.env.make_inspection_env`."""
    return lambda: make_inspection_env(cfg, kind, reward_map=reward_map, initial_inspected=initial_inspected)


def policy_env_factory(cfg: dict, kind: str, inputs: dict[str, Path]):
    """The env constructor of ``kind`` with its objective's input (reward model or coverage)."""
    if kind == "splatrl":
        return make_env_factory(cfg, kind, reward_map=SunSHRewardMap.load(Path(inputs["reward_model"]) / REWARD_MAP_FILE))
    init = initial_coverage_from_views(load_views(inputs["dataset"], "train"), CoverageConfig.from_dict(cfg.get("coverage")))
    return make_env_factory(cfg, kind, initial_inspected=init)
