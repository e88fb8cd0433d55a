"""Run a policy for one episode and return its capture record and trajectory as plain tables."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pandas as pd

from splatrl.orbit.hcw import propagate

ATTEMPT_COLUMNS = [
    "step", "time_s", "true_anomaly", "x", "y", "z", "view_x", "view_y", "view_z",
    "sun_x", "sun_y", "sun_z", "valid", "novel", "success", "reward",
]  # fmt: skip
"""Per capture request of an episode (successful or not; a rollout folder's ``attempts.csv``)."""


@dataclass
class EpisodeResult:
    """One episode of an inspection env.

    captures: one row per requested capture, columns :data:`ATTEMPT_COLUMNS` (+ ``waypoints_new``
        in the coverage env); positions in m, directions unit body-frame, angles in rad.
    decisions: one row per step: step, time_s and true_anomaly at the decision, state x..vz
        (m, m/s) before the manoeuvre, dv_x..dv_z (m/s), tau (s), reward, event.
    final_state: [6] state after the last step.  dense: [M, 7] rows (time_s, x..vz) sampled every
        ``dense_dt_s`` along every coast (None unless requested), for trajectory plots.
    total_reward, delta_v_used (m/s), n_captures (successful), event (how it ended).
    """

    captures: pd.DataFrame
    decisions: pd.DataFrame
    final_state: np.ndarray
    dense: np.ndarray | None
    total_reward: float
    delta_v_used: float
    n_captures: int
    event: str


def _act(policy, obs: np.ndarray, deterministic: bool) -> np.ndarray:
    if hasattr(policy, "predict"):  # Stable-Baselines3 model or policy
        action, _ = policy.predict(obs, deterministic=deterministic)
        return np.asarray(action)
    return np.asarray(policy(obs))


def run_episode(
    env: gym.Env,
    policy: Callable[[np.ndarray], np.ndarray],
    seed: int | None = None,
    options: dict | None = None,
    deterministic: bool = True,
    max_steps: int | None = None,
    dense_dt_s: float | None = None,
) -> EpisodeResult:
    """Roll out ``policy`` in ``env`` (an inspection env, possibly wrapped) until it ends.

    ``policy`` is any callable obs -> action [5] or an object with SB3's
    ``predict(obs, deterministic=...)``. ``seed``/``options`` go to ``env.reset``; ``max_steps``
    (> 0) stops early with event "max_steps"; ``dense_dt_s`` (> 0) also samples each coast.
    """
    if max_steps is not None and max_steps <= 0:
        raise ValueError(f"max_steps must be > 0 or None, got {max_steps!r}")
    if dense_dt_s is not None and not dense_dt_s > 0:
        raise ValueError(f"dense_dt_s must be > 0 or None, got {dense_dt_s!r}")
    base = env.unwrapped
    obs, info = env.reset(seed=seed, options=options)
    captures, decisions, dense = [], [], []
    total, step, event = 0.0, 0, ""
    while True:
        state, t0, nu0 = base.state, info["time_s"], info["true_anomaly"]
        obs, reward, terminated, truncated, info = env.step(_act(policy, obs, deterministic))
        total += float(reward)
        cap = info["capture"]
        if cap is not None:
            row = {"step": step, "time_s": cap["time_s"], "true_anomaly": cap["true_anomaly"]}
            row.update(zip("xyz", cap["position"]))
            row.update(zip(("view_x", "view_y", "view_z"), cap["view_dir"]))
            row.update(zip(("sun_x", "sun_y", "sun_z"), cap["sun_dir"]))
            row.update({k: v for k, v in cap.items() if k not in ("position", "view_dir", "sun_dir", "time_s", "true_anomaly")})
            captures.append(row)
        dv, tau = info["delta_v"], info["tau"]
        decisions.append(
            {"step": step, "time_s": t0, "true_anomaly": nu0,
             **dict(zip(("x", "y", "z", "vx", "vy", "vz"), state)),
             "dv_x": dv[0], "dv_y": dv[1], "dv_z": dv[2], "tau": tau, "reward": float(reward), "event": info["event"]}
        )  # fmt: skip
        if dense_dt_s is not None and tau > 0:
            ts = np.append(np.arange(0.0, tau, dense_dt_s), tau)
            kicked = state + np.concatenate([np.zeros(3), dv])
            dense.append(np.column_stack([t0 + ts, propagate(np.broadcast_to(kicked, (ts.size, 6)), ts, base.n)]))
        step += 1
        if terminated or truncated:
            event = info["event"]
            break
        if max_steps is not None and step >= max_steps:
            event = "max_steps"
            break
    cap_df = pd.DataFrame(captures, columns=None if captures else ATTEMPT_COLUMNS)
    return EpisodeResult(
        captures=cap_df,
        decisions=pd.DataFrame(decisions),
        final_state=base.state,
        dense=np.concatenate(dense) if dense else (None if dense_dt_s is None else np.zeros((0, 7))),
        total_reward=total,
        delta_v_used=float(info["delta_v_used"]),
        n_captures=int(info["n_captures"]),
        event=event,
    )
