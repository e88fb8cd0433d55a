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

Speed without a changed result: SB3 builds a ``torch.distributions.Normal`` (and validates its
arguments) and calls every ``nn.Module`` through its hook machinery for each vector step of 4
decisions, which costs several times the MLP's arithmetic. :meth:`SMDPPPO.collect_rollouts` runs
the same operations in the same order on the same tensors (the policy's own layers' ``forward``,
the same ``normal_()`` draw from torch's generator, the same log-density formula), so actions,
values, log-probabilities and with them the trained weights are bit-identical to stock SB3
(``tests/test_ppo_fast.py`` checks with ``torch.equal``); policies it cannot mirror (other
distributions, gSDE, squashed or dict spaces, non-flat extractors) take SB3's own path. During
``learn`` torch's distribution argument checks are off (they only validate, never change a value)
and Adam runs as torch's multi-tensor ``foreach`` variant (same arithmetic, fewer kernel calls).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import FlattenExtractor

def smdp_discount(tau, beta: float) -> np.ndarray:
    """γ_t = exp(−β τ_t) of coast durations ``tau`` [s] (any shape); ``beta`` [1/s] is
    ``ppo.beta`` (paper eq. 8: 1e-4)."""
    return np.exp(-float(beta) * np.asarray(tau, dtype=np.float64))


class SMDPRolloutBuffer(RolloutBuffer):
    """SB3 rollout buffer that also stores the coast duration τ_t [s] of each transition and
    computes advantages and returns with γ_t = exp(−β τ_t) (see the module docstring)."""

    def __init__(self, *args, beta: float, **kwargs):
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


@contextlib.contextmanager
def _no_distribution_checks():
    """torch.distributions' argument validation off (it raises on bad values, changes none)."""
    before = th.distributions.Distribution._validate_args
    th.distributions.Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        th.distributions.Distribution.set_default_validate_args(before)


@contextlib.contextmanager
def _foreach_adam(optimizer):
    """torch's multi-tensor (``foreach``) Adam for the duration: one kernel per operation over all
    parameters instead of one per parameter, the same element-wise arithmetic (the trained weights
    are tested equal). Afterwards the groups get the optimizer's constructed setting back (also
    after resuming from a checkpoint written inside ``learn``), so a saved optimizer state is SB3's."""
    groups = [g for g in optimizer.param_groups if "foreach" in g]
    for g in groups:
        g["foreach"] = True
    try:
        yield
    finally:
        for g in groups:
            g["foreach"] = optimizer.defaults.get("foreach")


def mirrors_sb3(model) -> bool:
    """Whether :meth:`SMDPPPO.collect_rollouts` can run its fast path for ``model``'s policy: an
    :class:`ActorCriticPolicy` with a shared flat extractor, a diagonal Gaussian over a Box action
    space without squashing or gSDE, and a non-image Box observation space."""
    p = model.policy
    return type(p) is ActorCriticPolicy and p.share_features_extractor \
        and type(p.features_extractor) is FlattenExtractor and type(p.action_dist) is DiagGaussianDistribution \
        and isinstance(model.action_space, spaces.Box) and isinstance(model.observation_space, spaces.Box) \
        and not is_image_space(model.observation_space) and not model.use_sde and not p.squash_output  # fmt: skip


class SMDPPPO(PPO):
    """PPO whose discount is γ_t = exp(−β τ_t) per transition (``beta`` [1/s]; ``gamma`` is not
    used and is fixed to 1, see the module docstring; ``ppo.beta``, required). ``fast`` (default)
    collects rollouts on the bit-identical fast path where :func:`mirrors_sb3`; False always uses
    SB3's. Other arguments are SB3 PPO's."""

    def __init__(self, policy, env, beta: float | None = None, fast: bool = True, **kwargs):
        if "gamma" in kwargs:
            raise ValueError("SMDPPPO: the discount is exp(-beta * tau); pass beta, not gamma")
        if beta is None and kwargs.get("_init_setup_model", True):  # SB3's load sets the saved beta itself
            raise TypeError("SMDPPPO: beta (ppo.beta, the sMDP discount rate [1/s]) is required")
        kwargs["rollout_buffer_class"] = SMDPRolloutBuffer
        kwargs["rollout_buffer_kwargs"] = {"beta": beta, **kwargs.get("rollout_buffer_kwargs", {})}
        self.beta = None if beta is None else float(beta)
        self.fast = bool(fast)
        super().__init__(policy, env, gamma=1.0, **kwargs)

    def learn(self, total_timesteps: int, callback=None, **kwargs):
        record = _RecordSteps()
        cb = record if callback is None else CallbackList([record, *(callback if isinstance(callback, list) else [callback])])
        if not self.fast:
            return super().learn(total_timesteps, callback=cb, **kwargs)
        with _no_distribution_checks(), _foreach_adam(self.policy.optimizer):
            return super().learn(total_timesteps, callback=cb, **kwargs)

    def _act(self, obs: np.ndarray):
        """(actions, values, log_probs) of SB3's ``policy(obs_as_tensor(obs))`` for a
        :func:`mirrors_sb3` policy, by the same operations without Module calls or a
        ``Normal`` object: features = obs.float().flatten(1); the actor and critic MLPs; values;
        mean; std = ones_like(mean) * exp(log_std); actions = mean + N(0, 1) * std (one
        ``normal_()`` of the mean's shape, as ``Normal.rsample``); and the summed log-density
        −(a − μ)² / (2σ²) − log σ − log √(2π)."""
        p = self.policy
        x = th.as_tensor(obs, device=self.device).float().flatten(1)
        latent_pi = latent_vf = x
        for layer in p.mlp_extractor.policy_net:
            latent_pi = layer.forward(latent_pi)
        for layer in p.mlp_extractor.value_net:
            latent_vf = layer.forward(latent_vf)
        values = p.value_net.forward(latent_vf)
        mean = p.action_net.forward(latent_pi)
        std = th.ones_like(mean) * p.log_std.exp()
        actions = mean + th.empty(mean.shape, dtype=mean.dtype, device=mean.device).normal_() * std
        log_prob = (-((actions - mean) ** 2) / (2 * std**2) - std.log() - math.log(math.sqrt(2 * math.pi))).sum(dim=1)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """SB3's ``OnPolicyAlgorithm.collect_rollouts`` (2.x) with the policy step of :meth:`_act`;
        every other statement, and the locals the callbacks see, as SB3's."""
        if not (self.fast and mirrors_sb3(self)):
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        low, high = self.action_space.low, self.action_space.high
        while n_steps < n_rollout_steps:
            with th.no_grad():
                actions, values, log_probs = self._act(self._last_obs)
            actions = actions.cpu().numpy()
            clipped_actions = np.clip(actions, low, high)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            for idx, done in enumerate(dones):  # a time limit bootstraps with V(terminal obs)
                if done and infos[idx].get("terminal_observation") is not None and infos[idx].get("TimeLimit.truncated", False):
                    terminal_obs = self.policy.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                    with th.no_grad():
                        terminal_value = self.policy.predict_values(terminal_obs)[0]
                    rewards[idx] += self.gamma * terminal_value
            rollout_buffer.add(self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs)
            self._last_obs = new_obs
            self._last_episode_starts = dones
        with th.no_grad():
            values = self.policy.predict_values(th.as_tensor(new_obs, device=self.device))
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True
