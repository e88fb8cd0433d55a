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
  (it knows the raw reward from :class:`_RecordSteps`, a callback that runs before SB3's bootstrap;
  the fast rollout path below records it inline).

Everything else is stock SB3 PPO (clipped surrogate eq. 7, value loss, entropy bonus).

Speed without a changed result. Stock SB3 spends most of a decision outside the arithmetic: for
each vector step of 4 decisions it builds a ``torch.distributions.Normal`` (validating its
arguments), calls every ``nn.Module`` through its hook machinery and copies the transition through
``RolloutBuffer.add``; for each of the 80 minibatch updates per rollout it does the same in
``evaluate_actions`` and adds ``Optimizer.step``'s and ``clip_grad_norm_``'s per-call grouping,
profiling and look-ups. The fast paths (``fast=True``, for the policies :func:`mirrors_sb3`
accepts; others, and ``fast=False``, take SB3's own code) run the same torch operations in the same
order on tensors of the same shapes, so every value, and with them the trained weights, Adam state,
logged values and policy.zip bytes, are bit-identical to stock SB3 (``tests/test_ppo_fast.py``
checks with ``torch.equal``, including the PPO options the default config does not use):

* :meth:`SMDPPPO.collect_rollouts`: the policy step of :class:`_Actor` (the layers called
  directly; std, 2σ² and log σ, which only ``log_std`` determines, once per rollout; the same
  ``normal_()`` draw), τ_t and the sMDP bootstrap recorded inline, the transition written into
  the buffer's arrays;
* :meth:`SMDPPPO.train`: ``PPO.train`` statement for statement, with the minibatches gathered from
  the flattened buffer after the same ``np.random.permutation``, ``Normal``'s log-density and
  entropy written out in torch's order, :func:`_clip_grad_norm` and :class:`_AdamStep` (the
  foreach calls torch's own Adam makes, whose arithmetic equals the single-tensor Adam SB3 runs on
  CPU) without the per-call bookkeeping.

What remains is arithmetic that must stay as it is to stay exact: the env steps, the small GEMMs
and tanh of the policy step at batch 4, and the forward, backward and Adam of the 80 updates
(``benchmarks/ppo.py`` prints the collection and update µs per decision of both paths).
"""

from __future__ import annotations

import math

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.utils import explained_variance
from torch import nn

from splatrl.rl.fused import ENTROPY_CONST, LOG_SQRT_2PI, FusedUpdate, NumpyPolicy, fused_layers

IMPLEMENTATIONS = ("numpy", "sb3", "c")
"""``ppo.implementation``: "numpy" (:mod:`splatrl.rl.fused`: the same algorithm and settings in
numpy, equal to SB3 in distribution, not bit for bit), "c" (:mod:`splatrl.rl.cfused`: fused.py's
algorithm with its arithmetic in the project's C, one call per policy step and per minibatch) or
"sb3" (SB3's arithmetic, bit for bit: the exact fast paths of this module, or SB3's own code with
``fast=False``)."""
_ROLLOUT_FIELDS = ("observations", "actions", "values", "log_probs", "advantages", "returns")  # RolloutBuffer.get's


def smdp_discount(tau, beta: float) -> np.ndarray:
    """γ_t = exp(−β τ_t) of coast durations ``tau`` [s] (any shape); ``beta`` [1/s] is
    ``ppo.beta`` (paper eq. 8: 1e-4)."""
    return np.exp(-float(beta) * np.asarray(tau, dtype=np.float64))


def smdp_rewards(reward, raw: np.ndarray, taus, truncated, beta: float) -> np.ndarray:
    """float32 rewards to store: SB3 (gamma = 1) added V(terminal_obs) to the ``truncated``
    ``reward``s; with the rewards ``raw`` (float64) from before that, this makes it γ_t V(terminal_obs).
    (A function, not a buffer method: policy.zip lists the buffer class's attributes.)"""
    reward = np.asarray(reward, dtype=np.float64)
    return np.where(truncated, raw + smdp_discount(taus, beta) * (reward - raw), reward).astype(np.float32)


def truncated_steps(dones, infos) -> list[bool]:
    """Which envs of a vector step ended by the time limit with a terminal observation: exactly
    the steps SB3 bootstraps with V(terminal obs)."""
    return [bool(d) and info.get("terminal_observation") is not None and bool(info.get("TimeLimit.truncated"))
            for d, info in zip(dones, infos)]  # fmt: skip


def step_taus(infos) -> list[float]:
    """``info["tau"]`` of every env of a vector step (KeyError naming the envs that gave none)."""
    try:
        return [info["tau"] for info in infos]
    except KeyError:
        missing = [i for i, info in enumerate(infos) if "tau" not in info]
        raise KeyError(f"sMDP PPO needs info['tau'] from every env step; env(s) {missing} gave none") from None


# policy.zip's readable "data" lists this class's attributes with its docstring: a new method or a
# docstring edit changes the bytes of every saved policy (helpers live at module level instead).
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
        self.taus[self.pos] = taus
        super().add(obs, action, smdp_rewards(reward, raw, taus, truncated, self.beta), episode_start, value, log_prob)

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
    """Hands τ_t, the raw rewards and the truncation flags of each vector step to the buffer
    (SB3's own rollout path; the fast path records them itself)."""

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        self.model.rollout_buffer.record_step(step_taus(infos), self.locals["rewards"], truncated_steps(dones, infos))
        return True


def mirrors_sb3(model) -> bool:
    """Whether :class:`SMDPPPO`'s fast paths (:meth:`SMDPPPO.collect_rollouts`,
    :meth:`SMDPPPO.train`) can run for ``model``'s policy: an :class:`ActorCriticPolicy` with a
    shared flat extractor, a diagonal Gaussian over a Box action space without squashing or gSDE,
    and a non-image Box observation space."""
    p = model.policy
    return type(p) is ActorCriticPolicy and p.share_features_extractor \
        and type(p.features_extractor) is FlattenExtractor and type(p.action_dist) is DiagGaussianDistribution \
        and isinstance(model.action_space, spaces.Box) and isinstance(model.observation_space, spaces.Box) \
        and not is_image_space(model.observation_space) and not model.use_sde and not p.squash_output  # fmt: skip


def _plain_adam(optimizer) -> bool:
    """Whether ``optimizer`` is torch's Adam as SB3 builds it (one group; no AMSGrad, weight decay,
    maximize, capturable, differentiable or fused variant; float hyperparameters; no step hooks),
    whose step :class:`_AdamStep` reproduces."""
    from torch.optim import optimizer as topt

    if type(optimizer) is not th.optim.Adam or len(optimizer.param_groups) != 1:
        return False
    g = optimizer.param_groups[0]
    return not (g["amsgrad"] or g["weight_decay"] or g["maximize"] or g["capturable"] or g["differentiable"]
                or g["fused"] or g.get("decoupled_weight_decay", False)) \
        and all(isinstance(v, float) for v in (g["lr"], *g["betas"], g["eps"])) \
        and not (optimizer._optimizer_step_pre_hooks or optimizer._optimizer_step_post_hooks
                 or topt._global_optimizer_pre_hooks or topt._global_optimizer_post_hooks)  # fmt: skip


def _layer_calls(layers) -> list:
    """The modules ``layers`` as plain calls, without ``nn.Module.__call__``: ``F.linear`` with
    a Linear's own weight and bias, ``torch.tanh`` for Tanh, any other module's ``forward``."""
    calls = []
    for layer in layers:
        if type(layer) is nn.Linear:
            calls.append(lambda x, w=layer.weight, b=layer.bias: F.linear(x, w, b))
        elif type(layer) is nn.Tanh:
            calls.append(th.tanh)
        else:
            calls.append(layer.forward)
    return calls


def _run(calls, x):
    for f in calls:
        x = f(x)
    return x


class _Actor:
    """SB3's ``policy(obs_as_tensor(obs))`` → (actions, values, log_probs) for a
    :func:`mirrors_sb3` policy, by the same operations on the same shapes: features =
    obs.float().flatten(1); the actor and critic MLPs; values; mean; std = ones_like(mean) *
    exp(log_std); actions = mean + N(0, 1) · std (one ``normal_()`` draw of the mean's shape, as
    ``Normal.rsample``); the summed log-density −(a − μ)² / (2σ²) − log σ − log √(2π). std,
    2σ² and log σ depend only on ``log_std``, which no rollout step changes, so they are
    computed once per rollout (the same kernels on the same inputs give the same values)."""

    def __init__(self, policy: ActorCriticPolicy, n_envs: int):
        p = policy
        self.pi, self.vf = _layer_calls(p.mlp_extractor.policy_net), _layer_calls(p.mlp_extractor.value_net)
        self.mean, self.value = _layer_calls([p.action_net])[0], _layer_calls([p.value_net])[0]
        self.device = p.device
        with th.no_grad():
            w = p.action_net.weight
            self.std = th.ones((n_envs, w.shape[0]), dtype=w.dtype, device=w.device) * p.log_std.exp()
            self.two_var = 2 * self.std**2
            self.log_std = self.std.log()

    def __call__(self, obs: np.ndarray):
        x = th.as_tensor(obs, device=self.device)
        if x.dtype != th.float32 or x.dim() != 2:
            x = x.float().flatten(1)
        values = self.value(_run(self.vf, x))
        mean = self.mean(_run(self.pi, x))
        actions = mean + th.empty(mean.shape, dtype=mean.dtype, device=mean.device).normal_() * self.std
        log_prob = (-((actions - mean) ** 2) / self.two_var - self.log_std - LOG_SQRT_2PI).sum(dim=1)
        return actions, values, log_prob


class DeterministicActor:
    """``model.predict(obs, deterministic=True)`` of a :func:`mirrors_sb3` model for one
    observation, by the same operations on the same shapes without predict's per-call work (the
    training-mode switch through every module, the observation checks and copies, the Gaussian
    distribution object): features = obs.float().flatten(1), the actor MLP and the action net
    (the Gaussian's mean, :func:`_layer_calls`), clipped to the action space. The same actions bit
    for bit (tests/test_ppo_fast.py), in about a third of the time per decision
    (``benchmarks/ppo.py`` prints both); :func:`splatrl.rl.train.evaluate` acts through it. The
    policy is put in evaluation mode once, here."""

    def __init__(self, model):
        if not mirrors_sb3(model):
            raise TypeError(f"DeterministicActor needs a model whose policy SMDPPPO's fast paths mirror (mirrors_sb3), "
                            f"got {type(model).__name__} with {type(getattr(model, 'policy', None)).__name__}")  # fmt: skip
        p = model.policy
        p.set_training_mode(False)
        self.mean = _layer_calls([*p.mlp_extractor.policy_net, p.action_net])
        self.device = p.device
        self.obs_shape = p.observation_space.shape
        self.low, self.high = p.action_space.low, p.action_space.high
        self.action_shape = p.action_space.shape

    def predict(self, observation, deterministic: bool = True):
        if not deterministic:
            raise ValueError("DeterministicActor acts deterministically; use the model's predict for sampled actions")
        obs = np.asarray(observation)
        if obs.shape != self.obs_shape:
            raise ValueError(f"DeterministicActor takes one observation of shape {self.obs_shape}, got {obs.shape}")
        with th.no_grad():
            x = th.as_tensor(obs.reshape((1, *self.obs_shape)), device=self.device).float().flatten(1)
            mean = _run(self.mean, x)
        actions = np.clip(mean.cpu().numpy().reshape((-1, *self.action_shape)), self.low, self.high)
        return actions.squeeze(axis=0), None


class _AdamStep:
    """One step of ``optimizer`` (a :func:`_plain_adam`), the same foreach calls with the same
    arguments as torch's ``_multi_tensor_adam`` (whose arithmetic equals the single-tensor Adam
    SB3 runs on CPU, checked by the tests) without ``Optimizer.step``'s per-call grouping,
    profiling and state look-ups. Until every parameter has a gradient and an Adam state (its
    first step), it calls ``optimizer.step()`` itself."""

    def __init__(self, optimizer):
        self.opt = optimizer
        self.group = optimizer.param_groups[0]
        self.params = list(self.group["params"])
        self.state = None

    def __call__(self) -> None:
        params = self.params
        grads = [p.grad for p in params]
        if self.state is None:
            states = [self.opt.state.get(p) for p in params]
            if any(g is None or g.is_sparse for g in grads) or not all(states):
                self.opt.step()
                return
            self.state = ([s["step"] for s in states], [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states])
        elif any(g is None for g in grads):
            self.opt.step()
            return
        steps, exp_avgs, exp_avg_sqs = self.state
        g = self.group
        beta1, beta2 = g["betas"]
        lr, eps = g["lr"], g["eps"]
        with th.no_grad():
            th._foreach_add_(steps, th.tensor(1.0, device="cpu"), alpha=1.0)
            th._foreach_lerp_(exp_avgs, grads, 1 - beta1)
            th._foreach_mul_(exp_avg_sqs, beta2)
            th._foreach_addcmul_(exp_avg_sqs, grads, grads, 1 - beta2)
            counts = th.stack(steps).tolist()  # the values _get_value(step) reads one by one
            step_size = [(lr / (1 - beta1**c)) * -1 for c in counts]
            bias_correction2_sqrt = [(1 - beta2**c) ** 0.5 for c in counts]
            exp_avg_sq_sqrt = th._foreach_sqrt(exp_avg_sqs)
            th._foreach_div_(exp_avg_sq_sqrt, bias_correction2_sqrt)
            th._foreach_add_(exp_avg_sq_sqrt, eps)
            th._foreach_addcdiv_(params, exp_avgs, exp_avg_sq_sqrt, step_size)


def _clip_grad_norm(params, max_norm: float) -> None:
    """``torch.nn.utils.clip_grad_norm_(params, max_norm)`` on CPU (2-norm): the per-tensor
    norms (``_foreach_norm`` runs ``linalg.vector_norm`` on each), the norm of their stack, the
    clamped coefficient max_norm / (norm + 1e-6), and each gradient multiplied by it."""
    with th.no_grad():
        grads = [p.grad for p in params if p.grad is not None]
        if not grads:
            return
        total_norm = th.linalg.vector_norm(th.stack(th._foreach_norm(grads, 2.0)), 2.0)
        clip_coef = float(max_norm) / (total_norm + 1e-6)
        th._foreach_mul_(grads, th.clamp(clip_coef, max=1.0))


class SMDPPPO(PPO):
    """PPO whose discount is γ_t = exp(−β τ_t) per transition (``beta`` [1/s]; ``gamma`` is not
    used and is fixed to 1, see the module docstring; ``ppo.beta``, required). ``fast`` (default)
    collects rollouts and trains on the bit-identical fast paths where :func:`mirrors_sb3`;
    False always uses SB3's. Other arguments are SB3 PPO's."""

    def __init__(self, policy, env, beta: float | None = None, fast: bool = True, implementation: str = "numpy",
                 **kwargs):
        if implementation not in IMPLEMENTATIONS:
            raise ValueError(f"SMDPPPO: implementation must be one of {IMPLEMENTATIONS}, got {implementation!r}")
        if "gamma" in kwargs:
            raise ValueError("SMDPPPO: the discount is exp(-beta * tau); pass beta, not gamma")
        if beta is None and kwargs.get("_init_setup_model", True):  # SB3's load sets the saved beta itself
            raise TypeError("SMDPPPO: beta (ppo.beta, the sMDP discount rate [1/s]) is required")
        kwargs["rollout_buffer_class"] = SMDPRolloutBuffer
        kwargs["rollout_buffer_kwargs"] = {"beta": beta, **kwargs.get("rollout_buffer_kwargs", {})}
        self.beta = None if beta is None else float(beta)
        self.fast = bool(fast)
        self.implementation = implementation
        super().__init__(policy, env, gamma=1.0, **kwargs)

    def _fast_collect(self) -> bool:
        return self.fast and mirrors_sb3(self)

    def _numpy_path(self) -> bool:
        """Whether rollouts and updates run on :mod:`splatrl.rl.fused` or its C twin
        :mod:`splatrl.rl.cfused` (``implementation`` "numpy" or "c", the fast paths on, a tanh MLP
        policy in float32 and torch's plain Adam)."""
        return getattr(self, "implementation", "sb3") in ("numpy", "c") and self._fast_collect() \
            and fused_layers(self.policy) is not None and _plain_adam(self.policy.optimizer)  # fmt: skip

    def _fused_classes(self):
        """(rollout policy step, minibatch update) classes of the fused path's ``implementation``."""
        if self.implementation == "c":
            from splatrl.rl.cfused import CFusedUpdate, CPolicy

            return CPolicy, CFusedUpdate
        return NumpyPolicy, FusedUpdate

    def learn(self, total_timesteps: int, callback=None, **kwargs):
        # SB3's rollout path learns τ_t through a callback; the fast path records it itself
        if not self._fast_collect():
            record = _RecordSteps()
            callback = record if callback is None else \
                CallbackList([record, *(callback if isinstance(callback, list) else [callback])])  # fmt: skip
        return super().learn(total_timesteps, callback=callback, **kwargs)

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """SB3's ``OnPolicyAlgorithm.collect_rollouts`` (2.x) with the policy step of
        :class:`_Actor` and the transition written straight into the buffer's arrays (what
        ``SMDPRolloutBuffer.add`` stores: τ_t, and γ_t V(terminal obs) for a time limit); the
        callbacks are called at the same points and see the same locals."""
        if not self._fast_collect():
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        numpy_path = self._numpy_path()
        act = self._fused_classes()[0](self.policy) if numpy_path else _Actor(self.policy, env.num_envs)
        low, high = self.action_space.low, self.action_space.high
        buf = rollout_buffer
        action_shape = (buf.n_envs, buf.action_dim)
        while n_steps < n_rollout_steps:
            if numpy_path:
                actions, values, log_probs = act(self._last_obs)
            else:
                with th.inference_mode():  # no_grad without the view and version tracking: the same values
                    actions, values, log_probs = act(self._last_obs)
                actions, values, log_probs = actions.cpu().numpy(), values.cpu().numpy().flatten(), log_probs.cpu().numpy()
            clipped_actions = np.clip(actions, low, high)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            taus = step_taus(infos)
            stored = rewards
            if dones.any():
                truncated = truncated_steps(dones, infos)
                raw = np.array(rewards, np.float64)
                for idx, done in enumerate(dones):  # SB3's time-limit bootstrap with V(terminal obs)
                    if done and infos[idx].get("terminal_observation") is not None and infos[idx].get("TimeLimit.truncated", False):
                        if numpy_path:
                            terminal_value = act.values(infos[idx]["terminal_observation"][None])[0]
                        else:
                            terminal_obs = self.policy.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                            with th.no_grad():
                                terminal_value = self.policy.predict_values(terminal_obs)[0]
                        rewards[idx] += self.gamma * terminal_value
                stored = smdp_rewards(rewards, raw, taus, truncated, buf.beta)
            pos = buf.pos
            buf.observations[pos] = self._last_obs
            buf.actions[pos] = actions.reshape(action_shape)
            buf.rewards[pos] = stored
            buf.episode_starts[pos] = self._last_episode_starts
            buf.values[pos] = values
            buf.log_probs[pos] = log_probs
            buf.taus[pos] = taus
            buf.pos += 1
            buf.full = buf.pos == buf.buffer_size
            self._last_obs = new_obs
            self._last_episode_starts = dones
        if numpy_path:
            values = th.from_numpy(act.values(new_obs))
        else:
            with th.no_grad():
                values = self.policy.predict_values(th.as_tensor(new_obs, device=self.device))
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def train(self) -> None:
        """SB3's ``PPO.train`` (2.x) for a :func:`mirrors_sb3` policy and a :func:`_plain_adam`
        optimizer, statement for statement: the same minibatch permutation (one
        ``np.random.permutation`` per epoch), the same tensors (gathered from the flattened
        buffer instead of copied from numpy), the same graph (the layers called directly, the
        ``Normal`` log-density and entropy written out, in SB3's and torch's order), loss,
        target-KL stop, backward, gradient clipping (:func:`_clip_grad_norm`), Adam step
        (:class:`_AdamStep`) and logged values; otherwise SB3's own."""
        if self._numpy_path():
            return self._train_numpy()
        if not (self._fast_collect() and _plain_adam(self.policy.optimizer)):
            return super().train()
        p = self.policy
        p.set_training_mode(True)
        self._update_learning_rate(p.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        if self.clip_range_vf is not None:
            clip_range_vf = self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]
        pi, vf = _layer_calls(p.mlp_extractor.policy_net), _layer_calls(p.mlp_extractor.value_net)
        action_net, value_net = _layer_calls([p.action_net])[0], _layer_calls([p.value_net])[0]
        params = list(p.parameters())
        adam_step = _AdamStep(p.optimizer)
        buf = self.rollout_buffer
        n = buf.buffer_size * buf.n_envs
        batch_size = n if self.batch_size is None else self.batch_size

        entropy_losses, pg_losses, value_losses, clip_fractions = [], [], [], []
        continue_training = True
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            indices = th.from_numpy(_epoch_order(buf))
            obs_all, act_all, val_all, logp_all, adv_all, ret_all = _flat_rollout(buf, self.device)
            for start in range(0, n, batch_size):
                batch = indices[start : start + batch_size]
                obs = obs_all.index_select(0, batch)
                actions = act_all.index_select(0, batch)
                old_values, old_log_prob = val_all.index_select(0, batch), logp_all.index_select(0, batch)
                advantages, returns = adv_all.index_select(0, batch), ret_all.index_select(0, batch)
                if obs.dtype != th.float32 or obs.dim() != 2:
                    obs = obs.float().flatten(1)
                # policy.evaluate_actions: mlp_extractor (actor, then critic), action_net, the
                # DiagGaussian (ones_like(mean) * exp(log_std), Normal's broadcast_all), log_prob,
                # value_net, entropy
                latent_pi, latent_vf = _run(pi, obs), _run(vf, obs)
                mean_actions = action_net(latent_pi)
                loc, scale = th.broadcast_tensors(mean_actions, th.ones_like(mean_actions) * p.log_std.exp())
                var = scale**2
                log_scale = scale.log()
                log_prob = (-((actions - loc) ** 2) / (2 * var) - log_scale - LOG_SQRT_2PI).sum(dim=1)
                values = value_net(latent_vf)
                entropy = (ENTROPY_CONST + th.log(scale)).sum(dim=1)
                values = values.flatten()
                if self.normalize_advantage and len(advantages) > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                ratio = th.exp(log_prob - old_log_prob)
                policy_loss_1 = advantages * ratio
                policy_loss_2 = advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                policy_loss = -th.min(policy_loss_1, policy_loss_2).mean()
                pg_losses.append(policy_loss.item())
                clip_fraction = th.mean((th.abs(ratio - 1) > clip_range).float()).item()
                clip_fractions.append(clip_fraction)
                if self.clip_range_vf is None:
                    values_pred = values
                else:
                    values_pred = old_values + th.clamp(values - old_values, -clip_range_vf, clip_range_vf)
                value_loss = F.mse_loss(returns, values_pred)
                value_losses.append(value_loss.item())
                entropy_loss = -th.mean(entropy)
                entropy_losses.append(entropy_loss.item())
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
                with th.no_grad():
                    log_ratio = log_prob - old_log_prob
                    approx_kl_div = th.mean((th.exp(log_ratio) - 1) - log_ratio).cpu().numpy()
                    approx_kl_divs.append(approx_kl_div)
                if self.target_kl is not None and approx_kl_div > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {approx_kl_div:.2f}")
                    break
                for param in params:  # optimizer.zero_grad() (set_to_none)
                    param.grad = None
                loss.backward()
                _clip_grad_norm(params, self.max_grad_norm)
                adam_step()
            self._n_updates += 1
            if not continue_training:
                break

        self._record_train(entropy_losses, pg_losses, value_losses, approx_kl_divs, clip_fractions, loss.item(),
                           clip_range, clip_range_vf if self.clip_range_vf is not None else None)

    def _record_train(self, entropy_losses, pg_losses, value_losses, approx_kl_divs, clip_fractions, loss: float,
                      clip_range, clip_range_vf) -> None:
        """The values SB3's ``PPO.train`` logs at the end of an update."""
        buf = self.rollout_buffer
        explained_var = explained_variance(buf.values.flatten(), buf.returns.flatten())
        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/value_loss", np.mean(value_losses))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        self.logger.record("train/loss", loss)
        self.logger.record("train/explained_variance", explained_var)
        self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)

    def _train_numpy(self) -> None:
        """``PPO.train`` on :class:`~splatrl.rl.fused.FusedUpdate`: the same epochs, the same
        minibatch order (one ``np.random.permutation`` per epoch), loss, target-KL stop, gradient
        clip and Adam, and the same logged values, computed in numpy."""
        p = self.policy
        p.set_training_mode(True)
        self._update_learning_rate(p.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        clip_range_vf = None if self.clip_range_vf is None else self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]
        update = self._fused_classes()[1](p, p.optimizer)
        buf = self.rollout_buffer
        n = buf.buffer_size * buf.n_envs
        batch_size = n if self.batch_size is None else self.batch_size
        logs: dict[str, list] = {k: [] for k in ("entropy_loss", "policy_loss", "value_loss", "clip_fraction")}
        loss = float("nan")
        continue_training = True
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            indices = _epoch_order(buf)
            obs_all, act_all = buf.observations, buf.actions.astype(np.float32, copy=False)
            val_all, logp_all, adv_all, ret_all = (buf.__dict__[k].reshape(-1) for k in _ROLLOUT_FIELDS[2:])
            for start in range(0, n, batch_size):
                b = indices[start : start + batch_size]
                out = update.loss_and_grad(obs_all[b], act_all[b], val_all[b], logp_all[b], adv_all[b], ret_all[b],
                                           clip_range, clip_range_vf, self.normalize_advantage, self.ent_coef,
                                           self.vf_coef)  # fmt: skip
                for k in logs:
                    logs[k].append(out[k])
                loss = out["loss"]
                approx_kl_divs.append(out["approx_kl"])
                if self.target_kl is not None and out["approx_kl"] > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {out['approx_kl']:.2f}")
                    break
                update.clip_and_step(self.max_grad_norm)
            self._n_updates += 1
            if not continue_training:
                break
        update.finish()
        self._record_train(logs["entropy_loss"], logs["policy_loss"], logs["value_loss"], approx_kl_divs,
                           logs["clip_fraction"], loss, clip_range, clip_range_vf)


def _epoch_order(buf: RolloutBuffer) -> np.ndarray:
    """What ``RolloutBuffer.get`` does when an epoch starts: draw the permutation of the
    transitions from numpy's global RNG, then (on the rollout's first epoch) flatten the arrays to
    [n_steps · n_envs, ...] in place."""
    assert buf.full, ""
    indices = np.random.permutation(buf.buffer_size * buf.n_envs)
    if not buf.generator_ready:
        for name in _ROLLOUT_FIELDS:
            buf.__dict__[name] = buf.swap_and_flatten(buf.__dict__[name])
        buf.generator_ready = True
    return indices


def _flat_rollout(buf: RolloutBuffer, device) -> list[th.Tensor]:
    """Torch views of a flattened buffer's arrays as ``RolloutBuffer._get_samples`` reads them:
    observations as they are, actions as float32, values, log-probs, advantages and returns [N]."""
    obs = th.as_tensor(buf.observations, device=device)
    actions = th.as_tensor(buf.actions.astype(np.float32, copy=False), device=device)
    return [obs, actions, *(th.as_tensor(buf.__dict__[k], device=device).reshape(-1) for k in _ROLLOUT_FIELDS[2:])]
