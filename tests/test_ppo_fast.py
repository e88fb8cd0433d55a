"""The exact fast PPO path (``ppo.implementation: sb3``) changes no number: SerialVecEnv equals DummyVecEnv step for step, and a
training through SMDPPPO's fast rollout and update paths (direct layer calls, no Normal object,
the transitions written into the buffer, Adam's foreach step and the gradient clipping without
their bookkeeping) ends with exactly the weights, optimizer state, logged values, curve and
policy.zip bytes of stock SB3 (``fast=False``: DummyVecEnv, SB3's collect_rollouts and train)."""

import hashlib

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv

from splatrl.config import deep_update, default_config
from splatrl.rl.config import PPOConfig
from splatrl.rl.smdp import SMDPPPO, mirrors_sb3
from splatrl.rl.train import make_env_factory, save_policy, train_policy
from splatrl.rl.vec_env import SerialVecEnv

# short episodes: a 0.3-orbit time limit, so truncations (and their value bootstrap) happen often
SHORT = deep_update(default_config(), {"env": {"max_orbits": 0.3}})


def _same_info(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, dict) or isinstance(y, dict):
            if (x is None) != (y is None) or (x is not None and not _same_info(x, y)):
                return False
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


@pytest.mark.parametrize("kind", ["coverage", "splatrl"])
def test_serial_vec_env_equals_dummy_vec_env_step_for_step(kind):
    make = make_env_factory(SHORT, kind)
    fast, stock = SerialVecEnv([make] * 3), DummyVecEnv([make] * 3)
    fast.seed(4), stock.seed(4)
    assert np.array_equal(fast.reset(), stock.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(400):
        a = rng.uniform(-1, 1, (3, 5)).astype(np.float32)
        a[:, 4] -= 0.3
        (o1, r1, d1, i1), (o2, r2, d2, i2) = fast.step(a), stock.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        assert r1.dtype == r2.dtype and d1.dtype == d2.dtype and o1.dtype == o2.dtype
        assert all(_same_info(x, y) for x, y in zip(i1, i2))
        ends += int(d1.sum())
    assert ends >= 5  # auto-resets were exercised


def _no_sb3_loops(monkeypatch):
    """Make SB3's own collect_rollouts and train raise: a fast path that fell back to them (and
    so trivially matched stock SB3) fails the test."""

    def refuse(*args, **kwargs):
        raise AssertionError("the fast path fell back to SB3's own loop")

    monkeypatch.setattr(OnPolicyAlgorithm, "collect_rollouts", refuse)
    monkeypatch.setattr(PPO, "train", refuse)


def _train(make, cfg, fast, tmp_path, name, monkeypatch):
    with monkeypatch.context() as m:
        if fast:
            _no_sb3_loops(m)
        model, curve, _ = train_policy(make, cfg, seed=3, progress_bar=fast, fast=fast)
    save_policy(model, tmp_path / f"{name}.zip")
    return model, curve, hashlib.sha256((tmp_path / f"{name}.zip").read_bytes()).hexdigest()


def _assert_same_training(fast, stock):
    """Same weights, Adam state and groups, update count and logged train/ values."""
    for (k, v), (k2, v2) in zip(fast.policy.state_dict().items(), stock.policy.state_dict().items()):
        assert k == k2 and torch.equal(v, v2), k
    opt_f, opt_s = fast.policy.optimizer.state_dict(), stock.policy.optimizer.state_dict()
    for i in opt_s["state"]:
        for name in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(opt_f["state"][i][name], opt_s["state"][i][name]), (i, name)
    assert opt_f["param_groups"] == opt_s["param_groups"]  # the zip saves SB3's optimizer settings
    assert fast._n_updates == stock._n_updates and fast.num_timesteps == stock.num_timesteps
    logged_f, logged_s = dict(fast.logger.name_to_value), dict(stock.logger.name_to_value)
    assert logged_f.keys() == logged_s.keys() and all(
        logged_f[k] == logged_s[k] or (np.isnan(logged_f[k]) and np.isnan(logged_s[k])) for k in logged_s)


@pytest.mark.parametrize("kind", ["coverage", "splatrl"])
def test_fast_training_is_bit_identical_to_stock_sb3(kind, tmp_path, monkeypatch):
    """Four rollouts of 0.3-orbit episodes: time-limit bootstraps, terminations and auto-resets
    inside rollouts, a minibatch size that does not divide the rollout (384 = 4 × 96)."""
    make = make_env_factory(SHORT, kind)
    cfg = PPOConfig.default(**{"total_timesteps": 1536, "n_envs": 3, "n_steps": 128, "batch_size": 96, "n_epochs": 3,
                               "implementation": "sb3"})
    fast, curve_f, zip_f = _train(make, cfg, True, tmp_path, "fast", monkeypatch)
    stock, curve_s, zip_s = _train(make, cfg, False, tmp_path, "stock", monkeypatch)
    assert isinstance(fast.env, SerialVecEnv) and type(stock.env) is DummyVecEnv and mirrors_sb3(fast)
    _assert_same_training(fast, stock)
    wall = [c for c in curve_f.columns if c == "wall_s"]
    assert curve_f.drop(columns=wall).equals(curve_s.drop(columns=wall))
    assert curve_f["event_time_limit"].sum() > 0  # the truncation bootstrap ran
    assert curve_f["episodes"].sum() > curve_f["event_time_limit"].sum()  # and other episode ends
    assert zip_f == zip_s
    obs = make().reset(seed=11)[0]
    assert np.array_equal(fast.predict(obs, deterministic=True)[0], stock.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("options", [
    {"target_kl": 1e-4, "clip_range_vf": 0.1, "batch_size": 80},  # early stop; clipped value loss; a short last batch
    {"normalize_advantage": False, "ent_coef": 0.01, "batch_size": 192, "learning_rate": lambda p: 1e-3 * p},
])  # fmt: skip
def test_fast_update_mirrors_sb3s_other_ppo_options(options, monkeypatch):
    """The branches of PPO.train the default config does not take, fast against stock."""
    make = make_env_factory(SHORT, "coverage")
    models = {}
    for fast in (True, False):
        env = (SerialVecEnv if fast else DummyVecEnv)([make] * 2)
        env.seed(5)
        model = SMDPPPO("MlpPolicy", env, beta=SHORT["ppo"]["beta"], fast=fast, implementation="sb3", n_steps=96,
                        n_epochs=4, seed=5, device="cpu", **options)
        with monkeypatch.context() as m:
            if fast:
                _no_sb3_loops(m)
            model.learn(3 * 192)
        models[fast] = model
    _assert_same_training(models[True], models[False])
    if "target_kl" in options:  # the early stop happened: fewer than 3 rollouts × 4 epochs × 3 minibatches
        steps = models[True].policy.optimizer.state_dict()["state"][0]["step"]
        assert steps < 36, steps


def test_policies_it_cannot_mirror_take_sb3s_path():
    make = make_env_factory(SHORT, "coverage")
    env = DummyVecEnv([make])
    m = SMDPPPO("MlpPolicy", env, beta=SHORT["ppo"]["beta"], use_sde=True, n_steps=32, batch_size=32, n_epochs=1,
                seed=0, device="cpu")
    assert not mirrors_sb3(m)
    m.learn(64)  # SB3's own collect_rollouts (gSDE): runs, and the fast flag changes nothing
    assert m.num_timesteps == 64


@pytest.mark.parametrize("kind", ["coverage", "splatrl"])
def test_the_evaluation_actor_acts_as_sb3s_predict(kind):
    """DeterministicActor gives SB3's ``predict(obs, deterministic=True)`` bit for bit, clipping
    included (a scaled action net makes the mean leave [-1, 1]), and refuses sampled actions."""
    from splatrl.rl.smdp import DeterministicActor

    env = make_env_factory(SHORT, kind)()
    model = PPO("MlpPolicy", env, seed=3, device="cpu")
    with torch.no_grad():
        model.policy.action_net.weight.mul_(300.0)  # SB3 initialises the mean near 0; make it leave [-1, 1]
    actor = DeterministicActor(model)
    obs = np.random.default_rng(0).normal(scale=4.0, size=(300, *env.observation_space.shape)).astype(np.float32)
    want = np.stack([model.predict(o, deterministic=True)[0] for o in obs])
    got = np.stack([actor.predict(o)[0] for o in obs])
    assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
    assert (np.abs(want) == 1.0).any()  # the clip was exercised
    with pytest.raises(ValueError, match="deterministically"):
        actor.predict(obs[0], deterministic=False)
    with pytest.raises(ValueError, match="one observation"):
        actor.predict(obs[:2])
