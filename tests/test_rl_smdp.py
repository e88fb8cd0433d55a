"""sMDP PPO: GAE and returns with γ_t = exp(-β τ_t), the truncation bootstrap, the SB3 wiring."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.buffers import RolloutBuffer

from splatrl.rl.smdp import SMDPPPO, SMDPRolloutBuffer, smdp_discount

OBS = gym.spaces.Box(-1, 1, (3,), np.float32)
ACT = gym.spaces.Box(-1, 1, (2,), np.float32)
T, E = 16, 3  # buffer steps, envs


def _fill(buffers, taus, rng, truncated=None):
    """Add the same random transitions to every buffer (SMDP ones get τ first)."""
    truncated = np.zeros((T, E), bool) if truncated is None else truncated
    starts = rng.random((T, E)) < 0.2
    for t in range(T):
        obs, act = rng.normal(size=(E, 3)).astype(np.float32), rng.normal(size=(E, 2)).astype(np.float32)
        rew = rng.normal(size=E).astype(np.float32)
        val, logp = torch.as_tensor(rng.normal(size=(E, 1)), dtype=torch.float32), torch.zeros(E)
        for b in buffers:
            if isinstance(b, SMDPRolloutBuffer):
                b.record_step(taus[t], rew, truncated[t])
            b.add(obs, act, rew, starts[t], val, logp)
    last = torch.as_tensor(rng.normal(size=(E, 1)), dtype=torch.float32)
    dones = rng.random(E) < 0.5
    for b in buffers:
        b.compute_returns_and_advantage(last, dones)
    return last.numpy().ravel(), dones


def test_constant_tau_equals_sb3_gae_with_the_matching_gamma():
    tau, beta = 137.0, 1e-4
    gamma = math.exp(-beta * tau)
    smdp = SMDPRolloutBuffer(T, OBS, ACT, gae_lambda=0.9, n_envs=E, beta=beta)
    ref = RolloutBuffer(T, OBS, ACT, gae_lambda=0.9, gamma=gamma, n_envs=E)
    _fill([smdp, ref], np.full((T, E), tau), np.random.default_rng(0))
    np.testing.assert_allclose(smdp.advantages, ref.advantages, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(smdp.returns, ref.returns, rtol=1e-6, atol=1e-6)


def test_varying_tau_matches_a_direct_backward_recursion():
    beta, lam = 2e-3, 0.95  # a large β so the discounts differ a lot between steps
    rng = np.random.default_rng(1)
    taus = rng.uniform(10, 300, size=(T, E))
    buf = SMDPRolloutBuffer(T, OBS, ACT, gae_lambda=lam, n_envs=E, beta=beta)
    last, dones = _fill([buf], taus, rng)
    r, v, starts = buf.rewards, buf.values, buf.episode_starts
    for e in range(E):
        adv, ret_next = 0.0, None
        for t in reversed(range(T)):
            g = math.exp(-beta * taus[t, e])
            if t == T - 1:
                nonterm, v_next = 1.0 - float(dones[e]), last[e]
            else:
                nonterm, v_next = 1.0 - starts[t + 1, e], v[t + 1, e]
            delta = r[t, e] + g * v_next * nonterm - v[t, e]
            adv = delta + g * lam * nonterm * adv
            assert buf.advantages[t, e] == pytest.approx(adv, rel=1e-5, abs=1e-5)
            assert buf.returns[t, e] == pytest.approx(adv + v[t, e], rel=1e-5, abs=1e-5)


def test_truncated_bootstrap_uses_the_transition_discount():
    beta = 1e-3
    buf = SMDPRolloutBuffer(1, OBS, ACT, n_envs=2, beta=beta)
    raw = np.array([0.5, 0.25], np.float32)
    v_term = np.array([2.0, 3.0])
    taus = np.array([100.0, 200.0])
    truncated = np.array([True, False])
    buf.record_step(taus, raw, truncated)
    # What SB3 (gamma = 1) hands over: the raw reward plus V(terminal_obs) where truncated.
    with_sb3_bootstrap = raw + np.where(truncated, v_term, 0.0)
    buf.add(np.zeros((2, 3), np.float32), np.zeros((2, 2), np.float32), with_sb3_bootstrap.astype(np.float32),
            np.zeros(2), torch.zeros(2, 1), torch.zeros(2))
    assert buf.rewards[0, 0] == pytest.approx(0.5 + math.exp(-0.1) * 2.0, rel=1e-6)
    assert buf.rewards[0, 1] == pytest.approx(0.25)
    np.testing.assert_allclose(buf.taus[0], taus)


def test_add_without_recorded_tau_is_an_error():
    buf = SMDPRolloutBuffer(2, OBS, ACT, n_envs=1, beta=1e-4)
    with pytest.raises(RuntimeError, match="record_step"):
        buf.add(np.zeros((1, 3)), np.zeros((1, 2)), np.zeros(1), np.zeros(1), torch.zeros(1, 1), torch.zeros(1))


class _TauEnv(gym.Env):
    """Tiny env with a known coast per step (τ = 10 · step) and a time limit of 5 steps."""

    observation_space, action_space = OBS, ACT

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(3, np.float32), {"tau": 0.0}

    def step(self, action):
        self.k += 1
        return np.full(3, self.k / 5, np.float32), 1.0, False, self.k >= 5, {"tau": 10.0 * self.k}


def test_smdp_ppo_records_the_env_taus_and_learns(tmp_path):
    model = SMDPPPO("MlpPolicy", _TauEnv(), beta=1e-3, n_steps=20, batch_size=10, n_epochs=1, seed=0, device="cpu")
    assert model.gamma == 1.0 and isinstance(model.rollout_buffer, SMDPRolloutBuffer)
    model.learn(20)
    np.testing.assert_allclose(model.rollout_buffer.taus[:, 0], np.tile(10.0 * np.arange(1, 6), 4))
    with pytest.raises(ValueError, match="beta"):
        SMDPPPO("MlpPolicy", _TauEnv(), gamma=0.9)
    with pytest.raises(TypeError, match="beta"):  # ppo.beta has no default in code
        SMDPPPO("MlpPolicy", _TauEnv())
    model.save(tmp_path / "m.zip")
    loaded = SMDPPPO.load(tmp_path / "m.zip", device="cpu")  # the saved beta, not a default
    assert loaded.beta == 1e-3 and loaded.rollout_buffer.beta == 1e-3


def test_smdp_discount():
    np.testing.assert_allclose(smdp_discount([0.0, 1e4], 1e-4), [1.0, math.exp(-1.0)])
