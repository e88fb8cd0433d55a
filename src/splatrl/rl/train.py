"""Training and evaluating the inspection policies with sMDP PPO.

Both policies, Splat-RL and coverage, are trained by :func:`train_policy` with the same dynamics,
initial-state domain, budget, PPO settings, network, timesteps and seed; only the env ``kind``
(and with it the image reward and the observation tail) differs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import random
import time
from pathlib import Path
from collections import Counter
from collections.abc import Callable, Mapping

import numpy as np
import pandas as pd
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from splatrl.core.checkpoint import load_checkpoint, save_checkpoint
from splatrl.core.guards import check_step
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.env.config import CoverageConfig
from splatrl.env.coverage import fibonacci_waypoints, initial_coverage
from splatrl.env.inspection import EVENTS, InspectionEnv, make_inspection_env
from splatrl.env.rollout import run_episode
from splatrl.orbit.config import OrbitConfig
from splatrl.orbit.sun import in_eclipse, sun_direction_body
from splatrl.rl.config import PPOConfig
from splatrl.render.dataset import view_geometry
from splatrl.reward.model import REWARD_MAP_FILE, SunSHRewardMap
from splatrl.rl.fused import blas_threads
from splatrl.rl.smdp import SMDPPPO, DeterministicActor
from splatrl.rl.vec_env import SerialVecEnv

POLICY_FILE = "policy.zip"  # the SB3 model in a train_policy stage folder
POLICY_CURVE_FILE = "train_curve.csv"  # the curve (:data:`CURVE_COLUMNS` less wall_s) in a train_policy stage folder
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


def vec_env(make_env: Callable[[], InspectionEnv], n_envs: int, seed: int, fast: bool = True) -> DummyVecEnv:
    """``n_envs`` copies of ``make_env()`` in one process, seeded ``seed, seed + 1, ...``
    (``fast``: :class:`SerialVecEnv`, ``DummyVecEnv`` without the per-step copy of the infos)."""
    venv = (SerialVecEnv if fast else DummyVecEnv)([make_env] * n_envs)
    venv.seed(seed)
    return venv


class RolloutProgressBar(BaseCallback):
    """SB3's progress bar (``learn(progress_bar=True)``: the same tqdm/rich bar over the
    timesteps to train), advanced once per rollout instead of at every vector step."""

    def _on_training_start(self) -> None:
        from stable_baselines3.common.callbacks import tqdm

        if tqdm is None:
            raise ImportError("the progress bar needs tqdm and rich (pip install stable-baselines3[extra])")
        self.pbar = tqdm(total=self.locals["total_timesteps"] - self.model.num_timesteps)
        self.shown = self.model.num_timesteps

    def _advance(self) -> None:
        self.pbar.update(self.model.num_timesteps - self.shown)
        self.shown = self.model.num_timesteps

    def _on_rollout_end(self) -> None:
        self._advance()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._advance()
        self.pbar.refresh()
        self.pbar.close()


CHECKPOINT_FILE = "ppo_checkpoint.pkl"  # the one (latest) checkpoint of a policy training run


def checkpoint_digest(cfg: PPOConfig, seed: int, init_from=None, venv=None) -> str:
    """SHA-256 of what determines a training run: the PPO settings (without
    ``checkpoint_interval``, which does not change the result), the seed, the bytes of the
    warm-start file and the env's spaces. A checkpoint is resumed only when its digest matches."""
    h = hashlib.sha256()
    doc = {k: v for k, v in dataclasses.asdict(cfg).items() if k != "checkpoint_interval"}
    h.update(json.dumps({"cfg": doc, "seed": int(seed)}, sort_keys=True, default=str).encode())
    if init_from is not None:
        h.update(Path(init_from).read_bytes())
    if venv is not None:
        h.update(repr((venv.observation_space, venv.action_space, venv.num_envs)).encode())
    return h.hexdigest()


class PolicyCheckpoint(BaseCallback):
    """At the start of a rollout, once ``interval`` timesteps have passed since the last
    checkpoint, writes (atomically: temporary file, then ``os.replace``) everything the rest of the
    run depends on: policy weights and Adam state, the VecEnv with its envs (their states and
    ``np_random``), SB3's last observation and episode starts, the timestep, update and episode
    counters, the episode-info buffers, the :class:`EpisodeLog` rows and partial returns, and the
    torch, numpy and Python global RNG states (SB3 samples actions with torch and minibatches with
    numpy). At a rollout start the previous rollout has been trained on and the buffer is empty,
    so nothing else is in flight."""

    def __init__(self, path: Path, interval: int, digest: str, log: EpisodeLog):
        super().__init__()
        self.path, self.interval, self.digest, self.log = Path(path), int(interval), digest, log
        self.next_at = interval

    def _on_training_start(self) -> None:
        self.next_at = (self.model.num_timesteps // self.interval + 1) * self.interval

    def _on_rollout_start(self) -> None:
        model = self.model
        if model.num_timesteps < self.next_at:
            return
        state = {
            "digest": self.digest, "num_timesteps": model.num_timesteps,
            "policy": model.policy.state_dict(), "optimizer": model.policy.optimizer.state_dict(),
            "venv": model.env, "venv_seeds": list(getattr(model.env, "_seeds", [])),
            "venv_options": list(getattr(model.env, "_options", [])),
            "last_obs": model._last_obs, "last_episode_starts": model._last_episode_starts,
            "n_updates": model._n_updates, "episode_num": model._episode_num,
            "ep_info_buffer": model.ep_info_buffer, "ep_success_buffer": model.ep_success_buffer,
            "log": {"rows": self.log.rows, "returns": self.log._returns, "done": self.log._done,
                    "elapsed_s": time.perf_counter() - self.log._t0},
            "torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state(), "python_rng": random.getstate(),
        }  # fmt: skip
        save_checkpoint(self.path, state)
        self.next_at = (model.num_timesteps // self.interval + 1) * self.interval

    def _on_step(self) -> bool:
        return True


def train_policy(make_env: Callable[[], InspectionEnv], cfg: PPOConfig, seed: int, tensorboard_dir=None,
                 init_from=None, progress_bar: bool = True, checkpoint_dir=None, checkpoint_interval: int | None = None,
                 fast: bool = True):
    """Train sMDP PPO on ``make_env`` copies; returns (model, curve DataFrame, wall seconds).

    ``init_from`` (a saved SB3 zip) warm-starts the network weights; the optimiser starts fresh.
    ``seed`` seeds the network, the env copies and SB3's sampling.
    ``checkpoint_dir``: folder of the run's checkpoint (:data:`CHECKPOINT_FILE`, see
    :class:`PolicyCheckpoint`), written every ``checkpoint_interval`` timesteps (None:
    ``cfg.checkpoint_interval``; 0: none) at rollout boundaries. When it holds a checkpoint of the
    same run, training continues from it to ``cfg.total_timesteps`` and, on CPU, ends with the same
    weights as an uninterrupted run. The wall seconds returned are this process's.
    ``cfg.implementation`` chooses PPO's arithmetic (:data:`splatrl.rl.smdp.IMPLEMENTATIONS`).
    ``fast`` (default): :class:`SerialVecEnv`, :class:`SMDPPPO`'s fast rollout and update paths
    and a progress bar advanced per rollout; False: ``DummyVecEnv`` and SB3's own code throughout
    (SB3's arithmetic whatever ``cfg.implementation`` says). With ``implementation: sb3`` both give
    the same weights, curve and policy.zip bytes (``tests/test_ppo_fast.py``).
    """
    interval = cfg.checkpoint_interval if checkpoint_interval is None else int(checkpoint_interval)
    torch.set_num_threads(cfg.threads)
    env = vec_env(make_env, cfg.n_envs, seed, fast=fast)
    ckpt_path = state = digest = None
    if checkpoint_dir is not None and interval > 0:
        Path(checkpoint_dir).mkdir(parents=True, exist_ok=True)
        ckpt_path = Path(checkpoint_dir) / CHECKPOINT_FILE
        digest = checkpoint_digest(cfg, seed, init_from, env)
        state = load_checkpoint(ckpt_path, digest, "train_policy")
        if state is not None:
            env.close()
            env = state["venv"]
    model = SMDPPPO(
        "MlpPolicy", env, beta=cfg.beta, fast=fast, implementation=cfg.implementation, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
        learning_rate=cfg.learning_rate, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm, policy_kwargs={"net_arch": list(cfg.net_arch)},
        tensorboard_log=None if tensorboard_dir is None else str(tensorboard_dir), seed=seed, device="cpu", verbose=0,
    )  # fmt: skip
    log = EpisodeLog(period_s=env.envs[0].unwrapped.period_s)
    callbacks: list[BaseCallback] = [log]
    if ckpt_path is not None:
        callbacks.append(PolicyCheckpoint(ckpt_path, interval, digest, log))
    if state is not None:
        _restore_policy_state(model, log, state, tensorboard_dir)
        print(f"train_policy: resumed from checkpoint {ckpt_path} at timestep {model.num_timesteps} "
              f"of {cfg.total_timesteps}", flush=True)
    elif init_from is not None:
        model.set_parameters(str(init_from), exact_match=True, device="cpu")
    if fast and progress_bar:  # the bar advanced per rollout (fast=False: SB3's, per vector step)
        callbacks.append(RolloutProgressBar())
    t0 = time.perf_counter()
    with blas_threads(cfg.threads):
        model.learn(cfg.total_timesteps - model.num_timesteps, callback=callbacks,
                    progress_bar=progress_bar and not fast, tb_log_name="ppo", reset_num_timesteps=state is None)
    return model, log.curve(), time.perf_counter() - t0


def _restore_policy_state(model: SMDPPPO, log: EpisodeLog, state: dict, tensorboard_dir) -> None:
    """Put the state of a :class:`PolicyCheckpoint` back into a freshly built ``model`` (whose env
    is the checkpoint's VecEnv) and ``log``."""
    from stable_baselines3.common.utils import configure_logger

    model.policy.load_state_dict(state["policy"])
    model.policy.optimizer.load_state_dict(state["optimizer"])
    # building the model re-seeded the VecEnv's pending reset seeds: put the saved ones back
    if hasattr(model.env, "_seeds"):
        model.env._seeds = list(state["venv_seeds"])
    if hasattr(model.env, "_options"):
        model.env._options = list(state["venv_options"])
    model._last_obs, model._last_episode_starts = state["last_obs"], state["last_episode_starts"]
    model.num_timesteps, model._n_updates, model._episode_num = state["num_timesteps"], state["n_updates"], state["episode_num"]
    model.ep_info_buffer, model.ep_success_buffer = state["ep_info_buffer"], state["ep_success_buffer"]
    log.rows, log._returns, log._done = list(state["log"]["rows"]), state["log"]["returns"], list(state["log"]["done"])
    log._t0 = time.perf_counter() - state["log"]["elapsed_s"]
    torch.set_rng_state(state["torch_rng"])
    np.random.set_state(state["numpy_rng"])
    random.setstate(state["python_rng"])
    # the same tensorboard run name (ppo_1) as an uninterrupted run, not SB3's "continue" name
    model.set_logger(configure_logger(model.verbose, None if tensorboard_dir is None else str(tensorboard_dir), "ppo", True))


def save_policy(model, path: Path) -> None:
    """Save an SB3 model as a zip whose bytes depend only on the model: the wall-clock
    ``start_time``, the ``tensorboard_log`` path (the job's temporary folder, named by its PID) and
    SMDPPPO's ``fast`` flag are left out; the readable copies of class attributes in ``data``, which carry
    the process's memory addresses (``<function ... at 0x7f...>``: another process, e.g. the same
    job under SLURM, gives other ones), lose the address (SB3 loads from the pickled
    ``:serialized:`` fields, not from these); ``system_info.txt`` (which SB3 only prints) keeps the
    library versions and loses the OS line's kernel build and C library (``platform.platform()``:
    two machines with the same locked environment gave other bytes from it alone); and the
    entries, which SB3 stamps with the current time, are rewritten with a fixed one (1980-01-01) in
    the same order and compression (``SMDPPPO.load``/``PPO.load`` read it as usual)."""
    import platform
    import re
    import zipfile

    path = Path(path)
    # the log path names the job's temporary folder; `fast` says how rollouts were collected, not
    # what was learnt (both paths give the same weights)
    model.save(path, exclude=["start_time", "tensorboard_log", "fast"])
    with zipfile.ZipFile(path) as src:
        entries = [(info, src.read(info.filename)) for info in src.infolist()]
    machine = {"data": lambda b: re.sub(rb" at 0x[0-9a-fA-F]+>", b">", b),
               "system_info.txt": lambda b: re.sub(rb"(?m)^- OS: .*$", f"- OS: {platform.system()}".encode(), b)}
    entries = [(info, machine.get(info.filename, lambda b: b)(data)) for info, data in entries]
    with zipfile.ZipFile(path, "w") as dst:
        for info, data in entries:
            fixed = zipfile.ZipInfo(info.filename, date_time=(1980, 1, 1, 0, 0, 0))
            fixed.compress_type, fixed.external_attr = info.compress_type, info.external_attr
            dst.writestr(fixed, data)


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
    if deterministic and hasattr(policy, "predict"):  # an SB3 model or policy: its deterministic actions, faster
        try:
            policy = DeterministicActor(policy)
        except TypeError:  # a model whose policy the fast paths do not mirror acts through its own predict
            pass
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
    cov = CoverageConfig.from_dict(env_cfg["coverage"])
    orbit = OrbitConfig.from_dict(env_cfg["orbit"])
    nu = 2 * math.pi * np.arange(n_nu) / n_nu
    lit = ~in_eclipse(nu, orbit.altitude_m, orbit.sun_longitude, orbit.sun_elevation)
    sun = sun_direction_body(nu[lit], orbit.sun_longitude, orbit.sun_elevation)
    normals = fibonacci_waypoints(cov.n_waypoints)
    return (normals @ sun.T >= math.cos(math.radians(cov.sun_angle_deg))).any(axis=1)


def make_env_factory(cfg: Mapping, kind: str, reward_map=None, initial_inspected=None) -> Callable[[], InspectionEnv]:
    """A no-argument constructor of the ``kind`` env from the project config (``env``, ``orbit``,
    ``coverage`` sections); see :func:`splatrl.env.make_inspection_env`."""
    return lambda: make_inspection_env(cfg, kind, reward_map=reward_map, initial_inspected=initial_inspected)


def with_prior_views(make_env: Callable[[], InspectionEnv], views: np.ndarray) -> Callable[[], InspectionEnv]:
    """``make_env`` whose envs start every episode with ``views`` [P, 3] in their novelty buffer
    (:attr:`InspectionEnv.default_prior_views`)."""
    views = np.asarray(views, dtype=np.float64).reshape(-1, 3)

    def make():
        env = make_env()
        env.default_prior_views = views
        return env

    return make


def with_start(make_env: Callable[[], InspectionEnv], state, true_anomaly: float) -> Callable[[], InspectionEnv]:
    """``make_env`` whose envs start every episode at ``state`` [6] (velocity noise of the env's
    ``init_velocity_sigma_mps`` added) and ``true_anomaly`` [rad] (:attr:`InspectionEnv.default_start`)."""
    state = np.asarray(state, dtype=np.float64).reshape(6)
    true_anomaly = float(true_anomaly)
    if not (np.all(np.isfinite(state)) and math.isfinite(true_anomaly)):
        raise ValueError(f"with_start: state and true anomaly must be finite, got {state.tolist()}, {true_anomaly!r}")

    def make():
        env = make_env()
        env.default_start = (state, true_anomaly)
        return env

    return make


def previous_end(rollout_dir: Path) -> tuple[np.ndarray, float]:
    """(final state [6], final true anomaly [rad]) of a rollout stage folder: where it ended."""
    path = Path(rollout_dir) / METRICS_FILE
    doc = json.loads(path.read_text())
    missing = [k for k in ("final_state", "final_true_anomaly") if k not in doc]
    if missing:
        raise KeyError(f"{path} lacks {missing}: not a finished rollout stage folder")
    return np.asarray(doc["final_state"], dtype=np.float64), float(doc["final_true_anomaly"])


def previous_views(rollout_dir: Path) -> np.ndarray:
    """View directions [P, 3] of a rollout stage folder's captures."""
    from splatrl.rl.captures import CAPTURES_FILE

    return pd.read_csv(Path(rollout_dir) / CAPTURES_FILE)[["view_x", "view_y", "view_z"]].to_numpy(np.float64)


def policy_env_factory(cfg: dict, kind: str, inputs: dict[str, Path]):
    """The env constructor of ``kind`` with its objective's input (reward model or coverage); with
    input ``previous`` (a rollout folder) every episode starts with its views in the novelty buffer
    and, when the job's variant (:class:`~splatrl.core.variants.TrainPolicyVariant`; a rollout's
    has no start) starts at "continue", from the state and true anomaly where it ended (the
    deployment condition of the second iteration)."""
    from splatrl.core.variants import TrainPolicyVariant

    start = TrainPolicyVariant.from_cfg(cfg).start
    if start == "continue" and "previous" not in inputs:
        raise KeyError("variant start 'continue' needs input 'previous' (the rollout whose end it starts from)")
    if kind == "splatrl":
        make = make_env_factory(cfg, kind, reward_map=SunSHRewardMap.load(Path(inputs["reward_model"]) / REWARD_MAP_FILE))
        if "previous" in inputs:
            make = with_prior_views(make, previous_views(inputs["previous"]))
            if start == "continue":
                make = with_start(make, *previous_end(inputs["previous"]))
        return make
    init = initial_coverage(*view_geometry(inputs["dataset"], "train"), CoverageConfig.from_dict(cfg["coverage"]))
    return make_env_factory(cfg, kind, initial_inspected=init)
