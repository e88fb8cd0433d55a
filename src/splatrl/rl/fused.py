"""sMDP PPO's arithmetic in numpy: the rollout's policy step and the whole minibatch update of
SB3's ``MlpPolicy`` as a few array operations each (``ppo.implementation: numpy``; the default,
``c``, is this algorithm with its arithmetic in C: :mod:`splatrl.rl.cfused`).

SB3's PPO spends most of a decision in the bookkeeping around tiny tensors: per minibatch of 256
its update makes dozens of torch calls (each with dispatch, autograd graph and version tracking)
for two 64-unit tanh MLPs, a diagonal Gaussian, the clipped loss, ``backward``, gradient clipping
and Adam. This module computes the same algorithm with the same settings by hand:

* forward: per network ``h_{k+1} = tanh(h_k W_kᵀ + b_k)``, then the action mean ``μ = h W_aᵀ + b_a``
  and the value ``v = g w_vᵀ + b_v``; the Gaussian log-density
  ``Σ_j −(a_j − μ_j)² / (2σ_j²) − log σ_j − log √(2π)`` with ``σ = exp(log_std)`` and its entropy
  ``Σ_j ½ + ½ log 2π + log σ_j``;
* the loss of SB3's ``PPO.train``: ``−mean(min(A r, A clip(r, 1 − ε, 1 + ε)))`` (advantages
  normalised per minibatch with the unbiased SD), ``vf_coef · mean((R − v)²)`` (with SB3's
  optional value clipping), ``ent_coef · (−mean(entropy))``; the target-KL stop;
* its gradient written out (reverse mode by hand: ∂/∂r of the clipped surrogate, then ∂ log p /∂μ
  = (a − μ)/σ², ∂ log p/∂ log σ = (a − μ)²/σ² − 1, the tanh layers' ``1 − h²``), the global 2-norm
  clip ``max_norm / (‖g‖ + 1e-6)`` capped at 1, and torch's Adam (β₁, β₂, ε, bias corrections)
  on one flat float32 vector of all parameters.

All of it is float32 like SB3's. It is the same computation as SB3's up to rounding: the sums run
in another order, numpy's ``tanh``/``exp`` are not torch's, and the ties of ``min`` (where the clip
is inactive) pass the whole gradient to the unclipped branch where torch splits it in halves that
add up to the same. So the trained weights differ from SB3's at the float level and are equal in
distribution (``docs/results/ppo_equivalence/``); ``ppo.implementation: sb3`` keeps SB3's own
arithmetic (bit for bit, :mod:`splatrl.rl.smdp`) for that comparison.

Nothing changes for SB3's users: the numpy arrays are the policy's own parameters (views of the
torch tensors during a rollout; one flat copy during an update, written back when it ends) and
the Adam moments and step counts are written into ``policy.optimizer``'s state after every update,
so ``policy.zip``, ``PPO.load``, checkpoints, bit-identical resume, the logger's values and the
callbacks are as with SB3. The torch generator still draws the exploration noise (the same
``normal_()`` call per vector step) and numpy's global generator the minibatch order.

Matrix products go to numpy's BLAS (OpenBLAS), held to ``ppo.threads`` threads while training
(:func:`blas_threads`).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch as th
from torch import nn

LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))  # torch.distributions.Normal.log_prob's constant
ENTROPY_CONST = 0.5 + 0.5 * math.log(2 * math.pi)  # Normal.entropy's, in its evaluation order


def fused_layers(policy) -> tuple[list[nn.Linear], list[nn.Linear]] | None:
    """The Linear layers of the actor and critic MLPs of an SB3 ``ActorCriticPolicy`` when each
    is Linear, Tanh, Linear, Tanh, ... (SB3's ``MlpPolicy`` for PPO) in float32; None otherwise."""
    nets = []
    for net in (policy.mlp_extractor.policy_net, policy.mlp_extractor.value_net):
        mods = list(net)
        if len(mods) % 2 or not all(type(m) is (nn.Linear if i % 2 == 0 else nn.Tanh) for i, m in enumerate(mods)):
            return None
        nets.append(mods[0::2])
    if any(p.dtype != th.float32 for p in policy.parameters()):
        return None
    return nets[0], nets[1]


@contextlib.contextmanager
def blas_threads(n: int):
    """numpy's BLAS held to ``n`` threads inside (threadpoolctl; OpenBLAS would otherwise spread a
    256 × 64 product over every core and spin on a busy machine)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=int(n), user_api="blas"):
        yield


class FlatParams:
    """A copy of the policy's parameters as one flat float32 vector ``theta``, with a gradient
    vector ``grad`` of the same layout, and matrix views into both (``layout["theta"]``,
    ``layout["grad"]``): ``first`` (W, b) the first layers of the actor and the critic stacked into
    one (both read the same features, so one product serves both), ``pi`` / ``vf`` the further
    (W, b) of each, ``action`` and ``value`` (W, b) of the heads and ``log_std``. ``width`` is the
    actor's first-layer width (its columns of the first layers' output)."""

    def __init__(self, policy):
        pi, vf = fused_layers(policy)
        self.params = list(policy.parameters())
        # the vector's order: both first-layer weights, both first-layer biases, then the rest in
        # policy.parameters() order
        first = [pi[0].weight, vf[0].weight, pi[0].bias, vf[0].bias]
        order = first + [p for p in self.params if not any(p is q for q in first)]
        self.offsets: dict[int, tuple[int, int]] = {}
        o = 0
        for p in order:
            self.offsets[id(p)] = (o, o + p.numel())
            o += p.numel()
        self.theta = np.empty(o, np.float32)
        self.grad = np.zeros_like(self.theta)
        for p in order:
            a, b = self.offsets[id(p)]
            self.theta[a:b] = p.detach().numpy().reshape(-1)
        self.width = pi[0].out_features
        rows = pi[0].out_features + vf[0].out_features
        w0, w1 = self.offsets[id(pi[0].weight)][0], self.offsets[id(vf[0].weight)][1]
        b0, b1 = self.offsets[id(pi[0].bias)][0], self.offsets[id(vf[0].bias)][1]

        def view(vec, p):
            a, b = self.offsets[id(p)]
            return vec[a:b].reshape(tuple(p.shape))

        self.layout = {}
        for name, vec in (("theta", self.theta), ("grad", self.grad)):
            self.layout[name] = {
                "first": (vec[w0:w1].reshape(rows, -1), vec[b0:b1]),
                "pi": [(view(vec, l.weight), view(vec, l.bias)) for l in pi[1:]],
                "vf": [(view(vec, l.weight), view(vec, l.bias)) for l in vf[1:]],
                "action": (view(vec, policy.action_net.weight), view(vec, policy.action_net.bias)),
                "value": (view(vec, policy.value_net.weight), view(vec, policy.value_net.bias)),
                "log_std": view(vec, policy.log_std),
            }  # fmt: skip

    def take(self, vec: np.ndarray, p) -> th.Tensor:
        """The part of ``vec`` (in this layout) that belongs to parameter ``p``, as a tensor of
        its shape (a view)."""
        a, b = self.offsets[id(p)]
        return th.from_numpy(vec[a:b].reshape(tuple(p.shape)))

    def put(self, vec: np.ndarray, p, tensor: th.Tensor) -> None:
        """Copy ``tensor`` (of parameter ``p``'s shape) into its part of ``vec``."""
        a, b = self.offsets[id(p)]
        vec[a:b] = tensor.detach().numpy().reshape(-1)

    def write_back(self) -> None:
        """Copy ``theta`` into the torch parameters."""
        with th.no_grad():
            for p in self.params:
                p.copy_(self.take(self.theta, p))


def _tanh_layer(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    h = x @ w.T
    h += b
    return np.tanh(h, out=h)


def forward(t: dict, width: int, x: np.ndarray):
    """Actor and critic of the layout ``t`` (:class:`FlatParams`) on features ``x`` [B, D]:
    (action mean [B, A], value [B], the first layers' output [B, H + H'], the actor's layer
    outputs, the critic's layer outputs), the last two starting with their part of the first."""
    h1 = _tanh_layer(x, *t["first"])
    acts_pi, acts_vf = [h1[:, :width]], [h1[:, width:]]
    for acts, layers in ((acts_pi, t["pi"]), (acts_vf, t["vf"])):
        for w, b in layers:
            acts.append(_tanh_layer(acts[-1], w, b))
    (wa, ba), (wv, bv) = t["action"], t["value"]
    return acts_pi[-1] @ wa.T + ba, (acts_vf[-1] @ wv.T + bv)[:, 0], h1, acts_pi, acts_vf


def _backward_layers(layers, grads, acts, g: np.ndarray) -> np.ndarray:
    """Back through one network's further tanh layers, given ∂L/∂(their last output) ``g``: their
    gradients into ``grads`` [(gW, gb)]; returns ∂L/∂(its part of the first layers' output)."""
    for k in range(len(layers) - 1, -1, -1):
        h = acts[k + 1]
        g = g * (1.0 - h * h)
        gw, gb = grads[k]
        np.matmul(g.T, acts[k], out=gw)
        np.sum(g, axis=0, out=gb)
        g = g @ layers[k][0]
    return g


class NumpyPolicy:
    """The rollout's policy step of an SB3 MlpPolicy in numpy on a :class:`FlatParams` copy of its
    parameters (no rollout step changes them): ``(actions, values, log_probs)`` of a batch of
    observations, with the Gaussian noise drawn by torch's generator exactly as SB3's
    ``Normal.rsample`` draws it (one ``normal_()`` of the mean's shape)."""

    def __init__(self, policy):
        flat = FlatParams(policy)
        self.t, self.width = flat.layout["theta"], flat.width
        log_std = self.t["log_std"]
        self.std = np.exp(log_std)
        self.two_var = 2 * self.std * self.std
        self.logp_const = np.float32(-(log_std.sum() + LOG_SQRT_2PI * log_std.size))

    @staticmethod
    def _obs(obs) -> np.ndarray:
        x = np.asarray(obs)
        return x.reshape(len(x), -1).astype(np.float32, copy=False)

    def values(self, obs) -> np.ndarray:
        """V(obs) [B] float32."""
        return forward(self.t, self.width, self._obs(obs))[1]

    def __call__(self, obs):
        mean, values, *_ = forward(self.t, self.width, self._obs(obs))
        noise = th.empty(mean.shape, dtype=th.float32).normal_().numpy()
        actions = mean + noise * self.std
        d = actions - mean
        log_prob = self.logp_const - (d * d / self.two_var).sum(axis=1)
        return actions, values, log_prob


class FusedUpdate:
    """PPO's minibatch update (loss, gradient, clip, Adam) in numpy for one ``train()`` call: the
    parameters and Adam moments are copied into flat vectors when it starts and written back into
    the policy and its optimizer by :meth:`finish`."""

    def __init__(self, policy, optimizer):
        self.opt = optimizer
        self.flat = flat = FlatParams(policy)
        self.group = optimizer.param_groups[0]
        state = [optimizer.state.get(p) for p in flat.params]
        self.m = np.zeros_like(flat.theta)
        self.v = np.zeros_like(flat.theta)
        self.step = 0.0
        if all(state):
            for p, s in zip(flat.params, state):
                flat.put(self.m, p, s["exp_avg"])
                flat.put(self.v, p, s["exp_avg_sq"])
            steps = {float(s["step"]) for s in state}
            if len(steps) != 1:
                raise ValueError(f"FusedUpdate: Adam step counts differ between parameters ({sorted(steps)})")
            self.step = steps.pop()
        elif any(state):
            raise ValueError("FusedUpdate: some parameters have Adam state and others none")

    def loss_and_grad(self, obs, actions, old_values, old_log_prob, advantages, returns, clip_range: float,
                      clip_range_vf: float | None, normalize_advantage: bool, ent_coef: float, vf_coef: float) -> dict:
        """Forward and backward of one minibatch into ``self.flat.grad``; returns the logged values
        (policy, value and entropy loss, loss, clip fraction, approximate KL)."""
        t, g, width = self.flat.layout["theta"], self.flat.layout["grad"], self.flat.width
        n = len(obs)
        x = obs.reshape(n, -1).astype(np.float32, copy=False)
        mean, values, h1, acts_pi, acts_vf = forward(t, width, x)
        wa, wv, log_std = t["action"][0], t["value"][0], t["log_std"]
        inv_var = np.exp(-2.0 * log_std)
        diff = actions - mean
        z2 = diff * diff * inv_var
        log_prob = -0.5 * z2.sum(axis=1) - (log_std.sum() + np.float32(LOG_SQRT_2PI * log_std.size))
        entropy = np.float32(ENTROPY_CONST * log_std.size) + log_std.sum()
        if normalize_advantage and n > 1:
            advantages = (advantages - advantages.mean()) / (advantages.std(ddof=1) + np.float32(1e-8))
        log_ratio = log_prob - old_log_prob
        ratio = np.exp(log_ratio)
        surr1, surr2 = advantages * ratio, advantages * np.clip(ratio, 1 - clip_range, 1 + clip_range)
        policy_loss = -float(np.minimum(surr1, surr2).mean())
        if clip_range_vf is None:
            values_pred, vf_pass = values, None
        else:
            dv = values - old_values
            values_pred = old_values + np.clip(dv, -clip_range_vf, clip_range_vf)
            vf_pass = np.abs(dv) <= clip_range_vf
        err = returns - values_pred
        value_loss = float((err * err).mean())
        entropy_loss = -float(entropy)
        # backward: ∂loss/∂r through the unclipped branch where it is the minimum (ties included)
        d_logp = np.where(surr1 <= surr2, advantages, np.float32(0.0)) * ratio * np.float32(-1.0 / n)
        d_mean = (d_logp[:, None] * diff) * inv_var
        g["log_std"][...] = (d_logp[:, None] * (z2 - 1.0)).sum(axis=0) - np.float32(ent_coef)
        d_values = err * np.float32(-2.0 * vf_coef / n)
        if vf_pass is not None:
            d_values = np.where(vf_pass, d_values, np.float32(0.0))
        gwa, gba = g["action"]
        np.matmul(d_mean.T, acts_pi[-1], out=gwa)
        np.sum(d_mean, axis=0, out=gba)
        gwv, gbv = g["value"]
        np.matmul(d_values[None, :], acts_vf[-1], out=gwv)
        gbv[...] = d_values.sum()
        g1 = np.empty_like(h1)
        g1[:, :width] = _backward_layers(t["pi"], g["pi"], acts_pi, d_mean @ wa)
        g1[:, width:] = _backward_layers(t["vf"], g["vf"], acts_vf, d_values[:, None] * wv)
        g1 *= 1.0 - h1 * h1
        gw1, gb1 = g["first"]
        np.matmul(g1.T, x, out=gw1)
        np.sum(g1, axis=0, out=gb1)
        return {
            "policy_loss": policy_loss, "value_loss": value_loss, "entropy_loss": entropy_loss,
            "loss": policy_loss + ent_coef * entropy_loss + vf_coef * value_loss,
            "clip_fraction": float((np.abs(ratio - 1) > clip_range).mean()),
            "approx_kl": float(((ratio - 1) - log_ratio).mean()),
        }  # fmt: skip

    def clip_and_step(self, max_grad_norm: float) -> None:
        """``clip_grad_norm_(max_grad_norm)`` on the whole gradient, then one Adam step."""
        grad = self.flat.grad
        norm = math.sqrt(float(np.dot(grad, grad)))
        coef = min(float(max_grad_norm) / (norm + 1e-6), 1.0)
        if coef < 1.0:
            grad *= np.float32(coef)
        gr = self.group
        beta1, beta2 = gr["betas"]
        self.step += 1.0
        m, v = self.m, self.v
        m += np.float32(1 - beta1) * (grad - m)  # torch's lerp
        v *= np.float32(beta2)
        v += np.float32(1 - beta2) * grad * grad
        denom = np.sqrt(v)
        denom *= np.float32(1.0 / math.sqrt(1 - beta2**self.step))
        denom += np.float32(gr["eps"])
        self.flat.theta -= np.float32(gr["lr"] / (1 - beta1**self.step)) * (m / denom)

    def finish(self) -> None:
        """Write the parameters into the policy and the Adam moments and step into its
        optimizer's state (created as torch's Adam creates it where it had none)."""
        flat = self.flat
        flat.write_back()
        for p in flat.params:
            s = self.opt.state[p]
            if not s:
                s["step"] = th.tensor(0.0, dtype=th.float32)
                s["exp_avg"] = th.zeros_like(p, memory_format=th.preserve_format)
                s["exp_avg_sq"] = th.zeros_like(p, memory_format=th.preserve_format)
            s["step"].fill_(self.step)
            s["exp_avg"].copy_(flat.take(self.m, p))
            s["exp_avg_sq"].copy_(flat.take(self.v, p))
