"""The fast PPO path changes no number: SerialVecEnv equals DummyVecEnv step for step, and a
training through SMDPPPO's fast rollout path (direct layer calls, no Normal object, no argument
checks, foreach Adam) ends with exactly the weights, optimizer state, curve and policy.zip bytes
of stock SB3 (``fast=False``)."""

import hashlib

import numpy as np
import pytest
import torch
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


def _train(make, cfg, fast, tmp_path, name):
    model, curve, _ = train_policy(make, cfg, seed=3, progress_bar=False, fast=fast)
    save_policy(model, tmp_path / f"{name}.zip")
    return model, curve, hashlib.sha256((tmp_path / f"{name}.zip").read_bytes()).hexdigest()


@pytest.mark.parametrize("kind", ["coverage", "splatrl"])
def test_fast_training_is_bit_identical_to_stock_sb3(kind, tmp_path):
    make = make_env_factory(SHORT, kind)
    cfg = PPOConfig.default(**{"total_timesteps": 1536, "n_envs": 3, "n_steps": 128, "batch_size": 96, "n_epochs": 3})
    fast, curve_f, zip_f = _train(make, cfg, True, tmp_path, "fast")
    stock, curve_s, zip_s = _train(make, cfg, False, tmp_path, "stock")
    assert isinstance(fast.env, SerialVecEnv) and type(stock.env) is DummyVecEnv and mirrors_sb3(fast)
    for (k, v), (k2, v2) in zip(fast.policy.state_dict().items(), stock.policy.state_dict().items()):
        assert k == k2 and torch.equal(v, v2), k
    opt_f, opt_s = fast.policy.optimizer.state_dict(), stock.policy.optimizer.state_dict()
    for i in opt_s["state"]:
        for name in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(opt_f["state"][i][name], opt_s["state"][i][name]), (i, name)
    assert opt_f["param_groups"] == opt_s["param_groups"]  # foreach is put back: the zip is SB3's
    wall = [c for c in curve_f.columns if c == "wall_s"]
    assert curve_f.drop(columns=wall).equals(curve_s.drop(columns=wall))
    assert curve_f["event_time_limit"].sum() > 0  # the truncation bootstrap ran
    assert zip_f == zip_s
    obs = make().reset(seed=11)[0]
    assert np.array_equal(fast.predict(obs, deterministic=True)[0], stock.predict(obs, deterministic=True)[0])


def test_policies_it_cannot_mirror_take_sb3s_path():
    make = make_env_factory(SHORT, "coverage")
    env = DummyVecEnv([make])
    m = SMDPPPO("MlpPolicy", env, beta=SHORT["ppo"]["beta"], use_sde=True, n_steps=32, batch_size=32, n_epochs=1,
                seed=0, device="cpu")
    assert not mirrors_sb3(m)
    m.learn(64)  # SB3's own collect_rollouts (gSDE): runs, and the fast flag changes nothing
    assert m.num_timesteps == 64
