"""The C kernels of ``ppo.implementation: c`` (csrc/ppo.c) beyond what test_ppo_numpy.py checks
against torch: their tanh is accurate to 2 ulp over the float range (with its signs, zeros and
saturation), a minibatch gives the same bytes on every call (no state carried between calls, so
no dependence on what ran before), and a network csrc/ppo.c cannot hold is refused with its shape
named."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.policies import ActorCriticPolicy

from splatrl.rl import cfused
from splatrl.rl.fused import FlatParams


def _policy(obs_dim=37, net_arch=None, seed=0):
    torch.manual_seed(seed)
    return ActorCriticPolicy(gym.spaces.Box(-1, 1, (obs_dim,), np.float32), gym.spaces.Box(-1, 1, (5,), np.float32),
                             lambda _: 3e-4, **({"net_arch": net_arch} if net_arch else {}))  # fmt: skip


def test_tanh_is_within_two_ulp():
    x = np.concatenate([np.linspace(-12, 12, 400001), np.geomspace(1e-30, 9, 20001), -np.geomspace(1e-30, 9, 2001)])
    x = x.astype(np.float32)
    got, want = cfused.tanh(x).astype(np.float64), np.tanh(x.astype(np.float64))
    ulp = np.spacing(np.abs(want).astype(np.float32)).astype(np.float64)
    assert (np.abs(got - want) / ulp).max() <= 2.0
    edge = cfused.tanh(np.array([0.0, -0.0, 9.5, -9.5, 1e30, -np.inf], np.float32))
    assert edge.tolist() == [0.0, 0.0, 1.0, -1.0, 1.0, -1.0] and np.signbit(edge[1]) and not np.signbit(edge[0])


def test_a_minibatch_gives_the_same_bytes_on_every_call():
    p = _policy()
    rng = np.random.default_rng(0)
    n = 131
    batch = (rng.normal(size=(n, 37)).astype(np.float32), rng.normal(size=(n, 5)).astype(np.float32),
             *(rng.normal(size=n).astype(np.float32) for _ in range(4)))  # fmt: skip
    grads = []
    for _ in range(3):
        upd = cfused.CFusedUpdate(p, p.optimizer)
        upd.ws.get(n)[:] = np.nan  # whatever the workspace held before
        upd.loss_and_grad(*batch, 0.2, None, True, 0.0, 0.5)
        grads.append(upd.flat.grad.tobytes())
    assert grads[0] == grads[1] == grads[2]
    assert np.isfinite(upd.flat.grad).all()


def test_policy_step_is_deterministic_and_matches_the_forward():
    p = _policy()
    step = cfused.CPolicy(p)
    obs = np.random.default_rng(1).uniform(-1, 1, (4, 37)).astype(np.float32)
    torch.manual_seed(3)
    a1, v1, l1 = step(obs)
    torch.manual_seed(3)
    a2, v2, l2 = step(obs)
    assert a1.tobytes() == a2.tobytes() and v1.tobytes() == v2.tobytes() and l1.tobytes() == l2.tobytes()
    assert np.array_equal(step.values(obs), v1)


def test_a_network_beyond_the_kernels_is_refused():
    p = _policy(net_arch=[8] * 18)
    with pytest.raises(ValueError, match="18 and 18 layers"):
        cfused.spec(p, FlatParams(p))


def test_policy_step_keeps_its_batch_buffers_apart_and_takes_any_layout():
    """The step keeps a noise buffer per batch size: calls of other sizes between two draws, and
    float64 or strided observations, give what a fresh step gives on float32 contiguous input."""
    p = _policy()
    obs = np.random.default_rng(2).uniform(-1, 1, (4, 37)).astype(np.float32)
    torch.manual_seed(5)
    want = [cfused.CPolicy(p)(obs) for _ in range(2)]
    step = cfused.CPolicy(p)
    torch.manual_seed(5)
    first = step(obs.astype(np.float64))
    state = torch.get_rng_state()
    step(obs[:3])  # another batch size: its own buffer, which must not change the next draw of 4
    torch.set_rng_state(state)
    second = step(np.asfortranarray(obs))
    for got, ref in zip((first, second), want):
        assert all(g.tobytes() == r.tobytes() for g, r in zip(got, ref))
    assert first[0] is not second[0]  # the actions are new arrays (the rollout buffer keeps them)
