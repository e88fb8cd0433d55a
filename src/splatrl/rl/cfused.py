"""sMDP PPO's arithmetic in the project's C (``ppo.implementation: c``, the default):
:mod:`splatrl.rl.fused`'s rollout step and minibatch update, each one call into ``csrc/ppo.c``.

The algorithm, settings, parameter layout (:class:`~splatrl.rl.fused.FlatParams`), RNG draws and
SB3 bookkeeping are fused.py's; only the arithmetic moves: the matrix products, tanh and the
loss's gradient are the C file's own loops (see its header), so the numbers round differently
from the numpy path's (OpenBLAS, numpy's tanh) and from SB3's, and they do not depend on which
BLAS or which SIMD loops the machine picks. Per minibatch of 256 the numpy path makes about 60
numpy calls and the C path one (``benchmarks/ppo.py`` measures both). Equal to SB3's PPO in
distribution over seeds: ``docs/results/ppo_equivalence_c/``.
"""

from __future__ import annotations

import ctypes
import glob
import math
import os

import numpy as np
import torch as th

from splatrl.rl.fused import ENTROPY_CONST, LOG_SQRT_2PI, FlatParams, FusedUpdate, fused_layers

_LIB = None


def lib() -> ctypes.CDLL:
    """The compiled ``_ppo_c`` library (built by setup.py beside this module), loaded once."""
    global _LIB
    if _LIB is None:
        here = os.path.dirname(os.path.abspath(__file__))
        found = sorted(glob.glob(os.path.join(here, "_ppo_c*.so")) + glob.glob(os.path.join(here, "_ppo_c*.pyd")))
        if not found:
            raise ImportError(f"the compiled PPO kernels _ppo_c are missing from {here}; build them with "
                              "`pip install --no-build-isolation -e .` (ppo.implementation: c needs them)")  # fmt: skip
        so = ctypes.CDLL(found[0])
        p, i32, i64, dbl = ctypes.c_void_p, ctypes.c_int, ctypes.c_int64, ctypes.c_double
        so.ppo_transpose.argtypes, so.ppo_transpose.restype = [p, p, p], i32
        so.ppo_workspace_floats.argtypes, so.ppo_workspace_floats.restype = [p, i32], i64
        so.ppo_forward.argtypes, so.ppo_forward.restype = [p, p, p, i32, p, p, p, p], i32
        so.ppo_loss_grad.argtypes, so.ppo_loss_grad.restype = [p, p, p, p, i32, p, p, p, p, p, p, p, p, p], i32
        so.ppo_clip_adam.argtypes, so.ppo_clip_adam.restype = [i64, p, p, p, p, dbl, dbl, dbl, dbl, dbl, dbl], None
        so.ppo_policy_step.argtypes = [p, p, p, i32, p, p, p, p, p, ctypes.c_float, p, p, p]
        so.ppo_policy_step.restype = i32
        so.ppo_tanh.argtypes, so.ppo_tanh.restype = [i64, p, p], None
        _LIB = so
    return _LIB


def spec(policy, flat: FlatParams) -> np.ndarray:
    """The int32 description of ``policy``'s networks inside ``flat.theta`` that csrc/ppo.c reads."""
    pi, vf = fused_layers(policy)
    off = lambda p: flat.offsets[id(p)][0]  # noqa: E731
    s = [pi[0].in_features, policy.action_net.out_features, pi[0].out_features + vf[0].out_features,
         pi[0].out_features, len(pi) - 1, len(vf) - 1, off(pi[0].weight), off(pi[0].bias)]  # fmt: skip
    for layer in [*pi[1:], *vf[1:]]:
        s += [layer.in_features, layer.out_features, off(layer.weight), off(layer.bias)]
    s += [off(policy.action_net.weight), off(policy.action_net.bias), off(policy.value_net.weight),
          off(policy.value_net.bias), off(policy.log_std)]  # fmt: skip
    if len(pi) > 17 or len(vf) > 17 or len(flat.theta) >= 2**31:
        raise ValueError(f"ppo.implementation c: networks of {len(pi)} and {len(vf)} layers and "
                         f"{len(flat.theta)} parameters are beyond csrc/ppo.c (16 further layers, 2^31 floats)")  # fmt: skip
    return np.asarray(s, dtype=np.int32)


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


def tanh(x: np.ndarray) -> np.ndarray:
    """tanh of a float32 array as csrc/ppo.c's layers compute it."""
    x = _c_array(x)
    out = np.empty_like(x)
    lib().ppo_tanh(x.size, _ptr(x), _ptr(out))
    return out


def _c_array(x, dtype=np.float32) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=dtype)


class _Workspace:
    """Scratch floats for a batch size, kept between calls."""

    def __init__(self, spec_arr: np.ndarray):
        self.spec, self.sizes = spec_arr, {}

    def get(self, batch: int) -> np.ndarray:
        ws = self.sizes.get(batch)
        if ws is None:
            n = lib().ppo_workspace_floats(_ptr(self.spec), batch)
            if n < 0:
                raise ValueError(f"csrc/ppo.c refused the network spec {self.spec.tolist()}")
            ws = self.sizes[batch] = np.zeros(n, np.float32)
        return ws


class CPolicy:
    """:class:`~splatrl.rl.fused.NumpyPolicy` on csrc/ppo.c: ``(actions, values, log_probs)`` of a
    batch of observations, the noise drawn by torch's generator as SB3's ``Normal.rsample``."""

    def __init__(self, policy):
        flat = FlatParams(policy)
        self.theta = flat.theta
        self.spec = spec(policy, flat)
        self.wt = np.zeros_like(self.theta)
        if lib().ppo_transpose(_ptr(self.spec), _ptr(self.theta), _ptr(self.wt)):
            raise ValueError(f"csrc/ppo.c refused the network spec {self.spec.tolist()}")
        self.ws = _Workspace(self.spec)
        self.n_actions = policy.action_net.out_features
        log_std = flat.layout["theta"]["log_std"]
        self.std = _c_array(np.exp(log_std))
        self.two_var = _c_array(2 * self.std * self.std)
        self.logp_const = np.float32(-(log_std.sum() + LOG_SQRT_2PI * log_std.size))
        self._batches: dict[int, tuple] = {}

    def _forward(self, obs):
        x = np.asarray(obs)
        x = _c_array(x.reshape(len(x), -1))
        n = len(x)
        mean, values = np.empty((n, self.n_actions), np.float32), np.empty(n, np.float32)
        lib().ppo_forward(_ptr(self.spec), _ptr(self.theta), _ptr(self.wt), n, _ptr(x), _ptr(self.ws.get(n)),
                          _ptr(mean), _ptr(values))  # fmt: skip
        return mean, values

    def values(self, obs) -> np.ndarray:
        """V(obs) [B] float32."""
        return self._forward(obs)[1]

    def _batch(self, n: int) -> tuple:
        """Per batch size: the noise tensor and its numpy view, and the addresses of the arrays
        every call passes (the parameters, the workspace, the noise, the std terms)."""
        got = self._batches.get(n)
        if got is None:
            noise_t = th.empty((n, self.n_actions), dtype=th.float32)
            noise = noise_t.numpy()
            got = self._batches[n] = (noise_t, noise, _ptr(self.spec), _ptr(self.theta), _ptr(self.wt),
                                      _ptr(self.ws.get(n)), _ptr(noise), _ptr(self.std), _ptr(self.two_var))  # fmt: skip
        return got

    def __call__(self, obs):
        x = obs
        if type(x) is not np.ndarray or x.ndim != 2 or x.dtype != np.float32 or not x.flags.c_contiguous:
            x = np.asarray(obs)
            x = _c_array(x.reshape(len(x), -1))
        n = len(x)
        noise_t, noise, p_spec, p_theta, p_wt, p_ws, p_noise, p_std, p_two_var = self._batch(n)
        noise_t.normal_()  # torch's generator, as SB3's Normal.rsample draws it
        actions, values, log_prob = np.empty_like(noise), np.empty(n, np.float32), np.empty(n, np.float32)
        lib().ppo_policy_step(p_spec, p_theta, p_wt, n, x.ctypes.data, p_ws, p_noise, p_std, p_two_var, self.logp_const,
                              actions.ctypes.data, values.ctypes.data, log_prob.ctypes.data)  # fmt: skip
        return actions, values, log_prob


class CFusedUpdate(FusedUpdate):
    """:class:`~splatrl.rl.fused.FusedUpdate` whose loss, gradient, clip and Adam step are one
    csrc/ppo.c call each (the parameters, Adam moments and write-back are FusedUpdate's)."""

    def __init__(self, policy, optimizer):
        super().__init__(policy, optimizer)
        self.spec = spec(policy, self.flat)
        self.wt = np.zeros_like(self.flat.theta)
        self.ws = _Workspace(self.spec)
        self.stats = np.zeros(6, np.float64)

    def loss_and_grad(self, obs, actions, old_values, old_log_prob, advantages, returns, clip_range: float,
                      clip_range_vf: float | None, normalize_advantage: bool, ent_coef: float, vf_coef: float) -> dict:
        n = len(obs)
        x = _c_array(obs.reshape(n, -1))
        arrays = [_c_array(a) for a in (actions, old_values, old_log_prob, advantages, returns)]
        coef = np.array([clip_range, math.nan if clip_range_vf is None else clip_range_vf, float(normalize_advantage),
                         ent_coef, vf_coef, LOG_SQRT_2PI, ENTROPY_CONST], np.float64)  # fmt: skip
        rc = lib().ppo_loss_grad(_ptr(self.spec), _ptr(self.flat.theta), _ptr(self.wt), _ptr(self.flat.grad), n, _ptr(x),
                                 *map(_ptr, arrays), _ptr(coef), _ptr(self.ws.get(n)), _ptr(self.stats))  # fmt: skip
        if rc:
            raise ValueError(f"csrc/ppo.c refused a minibatch of {n} for the spec {self.spec.tolist()}")
        s = self.stats.tolist()
        return {"policy_loss": s[0], "value_loss": s[1], "entropy_loss": s[2], "loss": s[3], "clip_fraction": s[4],
                "approx_kl": s[5]}  # fmt: skip

    def clip_and_step(self, max_grad_norm: float) -> None:
        gr = self.group
        beta1, beta2 = gr["betas"]
        self.step += 1.0
        f = self.flat
        lib().ppo_clip_adam(len(f.theta), _ptr(f.theta), _ptr(f.grad), _ptr(self.m), _ptr(self.v), float(max_grad_norm),
                            float(gr["lr"]), float(beta1), float(beta2), float(gr["eps"]), self.step)  # fmt: skip
