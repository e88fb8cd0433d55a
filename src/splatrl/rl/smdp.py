"""sMDP PPO on Stable-Baselines3: the transition-dependent discount γ_t = exp(−β τ_t) (paper eq. 8).

Each decision of the inspection env lasts ``info["tau"]`` seconds (the coast), so the discount
between decision t and t+1 is γ_t = exp(−β τ_t) instead of one fixed γ. The whole change to PPO
is here and small:

* :class:`SMDPRolloutBuffer` stores τ_t with every transition and runs GAE with γ_t:

      δ_t = r_t + γ_t V(s_{t+1}) (1 − d_{t+1}) − V(s_t)
      A_t = δ_t + γ_t λ (1 − d_{t+1}) A_{t+1},      R_t = A_t + V(s_t)

* the bootstrap of a truncated episode (time limit) uses the same γ_t: SB3 adds
  ``self.gamma * V(terminal_obs)`` to the last reward; :class:`SMDPPPO` runs with ``gamma = 1`` so
  that term is exactly V(terminal_obs), and the buffer replaces it by γ_t V(terminal_obs)
  (it knows the raw reward from :class:`_RecordSteps`, a callback that runs before SB3's bootstrap).

Everything else is stock SB3 PPO (clipped surrogate eq. 7, value loss, entropy bonus).
"""

from __future__ import annotations

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

DEFAULT_BETA = 1e-4  # paper eq. (8): β = 1e-4 per second


def smdp_discount(tau, beta: float = DEFAULT_BETA) -> np.ndarray:
    """γ_t = exp(−β τ_t) of coast durations ``tau`` [s] (any shape)."""
    return np.exp(-float(beta) * np.asarray(tau, dtype=np.float64))


class SMDPRolloutBuffer(RolloutBuffer):
    """SB3 rollout buffer that also stores the coast duration τ_t [s] of each transition and
    computes advantages and returns with γ_t = exp(−β τ_t) (see the module docstring)."""

    def __init__(self, *args, beta: float = DEFAULT_BETA, **kwargs):
        self.beta = float(beta)
        super().__init__(*args, **kwargs)

    def reset(self) -> None:
        super().reset()
        self.taus = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self._pending = None

    def record_step(self, taus: np.ndarray, raw_rewards: np.ndarray, truncated: np.ndarray) -> None:
        """Called by :class:`_RecordSteps` after each ``env.step``, before SB3 adds the transition:
        the coasts τ [n_envs] s, the rewards before any bootstrap, and which envs were truncated."""
        self._pending = (np.asarray(taus, np.float64), np.array(raw_rewards, np.float64), np.asarray(truncated, bool))

    def add(self, obs, action, reward, episode_start, value, log_prob) -> None:
        if self._pending is None:
            raise RuntimeError("SMDPRolloutBuffer.add without record_step: train with SMDPPPO, whose callback records τ")
        taus, raw, truncated = self._pending
        self._pending = None
        reward = np.asarray(reward, dtype=np.float64)
        # SB3 (gamma = 1) added V(terminal_obs) to truncated rewards: make it γ_t V(terminal_obs).
        reward = np.where(truncated, raw + smdp_discount(taus, self.beta) * (reward - raw), reward)
        self.taus[self.pos] = taus
        super().add(obs, action, reward.astype(np.float32), episode_start, value, log_prob)

    def compute_returns_and_advantage(self, last_values, dones: np.ndarray) -> None:
        last_values = last_values.clone().cpu().numpy().flatten()
        gammas = smdp_discount(self.taus, self.beta).astype(np.float32)
        last_gae_lam = 0.0
        for step in reversed(range(self.buffer_size)):
            if step == self.buffer_size - 1:
                next_non_terminal = 1.0 - dones.astype(np.float32)
                next_values = last_values
            else:
                next_non_terminal = 1.0 - self.episode_starts[step + 1]
                next_values = self.values[step + 1]
            g = gammas[step]
            delta = self.rewards[step] + g * next_values * next_non_terminal - self.values[step]
            last_gae_lam = delta + g * self.gae_lambda * next_non_terminal * last_gae_lam
            self.advantages[step] = last_gae_lam
        self.returns = self.advantages + self.values


class _RecordSteps(BaseCallback):
    """Hands τ_t, the raw rewards and the truncation flags of each vector step to the buffer."""

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        missing = [i for i, info in enumerate(infos) if "tau" not in info]
        if missing:
            raise KeyError(f"sMDP PPO needs info['tau'] from every env step; env(s) {missing} gave none")
        truncated = [bool(d) and info.get("terminal_observation") is not None and bool(info.get("TimeLimit.truncated"))
                     for d, info in zip(dones, infos)]
        self.model.rollout_buffer.record_step([info["tau"] for info in infos], self.locals["rewards"], truncated)
        return True


class SMDPPPO(PPO):
    """PPO whose discount is γ_t = exp(−β τ_t) per transition (``beta`` [1/s]; ``gamma`` is not
    used and is fixed to 1, see the module docstring). Other arguments are SB3 PPO's."""

    def __init__(self, policy, env, beta: float = DEFAULT_BETA, **kwargs):
        if "gamma" in kwargs:
            raise ValueError("SMDPPPO: the discount is exp(-beta * tau); pass beta, not gamma")
        kwargs["rollout_buffer_class"] = SMDPRolloutBuffer
        kwargs["rollout_buffer_kwargs"] = {"beta": beta, **kwargs.get("rollout_buffer_kwargs", {})}
        self.beta = float(beta)
        super().__init__(policy, env, gamma=1.0, **kwargs)

    def learn(self, total_timesteps: int, callback=None, **kwargs):
        record = _RecordSteps()
        cb = record if callback is None else CallbackList([record, *(callback if isinstance(callback, list) else [callback])])
        return super().learn(total_timesteps, callback=cb, **kwargs)
