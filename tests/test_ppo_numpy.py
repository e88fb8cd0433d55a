"""The fused PPO paths (``ppo.implementation: numpy``, :mod:`splatrl.rl.fused`, and
``ppo.implementation: c``, :mod:`splatrl.rl.cfused` on csrc/ppo.c) compute SB3's PPO: its loss, gradient, clipping and Adam step agree with torch autograd on SB3's own
``evaluate_actions`` to float32 rounding, its rollout step with SB3's policy step, and a training
through it is deterministic, never falls back to SB3's loops and saves a policy.zip that stock
``PPO.load`` reads and that acts as the trained model."""

import hashlib

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from stable_baselines3 import PPO
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv

from splatrl.config import deep_update, default_config
from splatrl.rl.config import PPOConfig
from splatrl.rl.cfused import CFusedUpdate, CPolicy
from splatrl.rl.fused import FusedUpdate, NumpyPolicy, fused_layers
from splatrl.rl import smdp
from splatrl.rl.smdp import SMDPPPO
from splatrl.rl.train import make_env_factory, save_policy, train_policy

SHORT = deep_update(default_config(), {"env": {"max_orbits": 0.3}})
UPDATES = {"numpy": FusedUpdate, "c": CFusedUpdate}
POLICIES = {"numpy": NumpyPolicy, "c": CPolicy}
IMPLS = pytest.mark.parametrize("impl", list(UPDATES))


def _model(n_envs=2, **kwargs):
    env = DummyVecEnv([make_env_factory(SHORT, "coverage")] * n_envs)
    env.seed(1)
    return SMDPPPO("MlpPolicy", env, beta=1e-4, n_steps=64, seed=2, device="cpu", **kwargs)


def _batch(policy, n=96, seed=0):
    rng = np.random.default_rng(seed)
    obs_dim, act_dim = policy.observation_space.shape[0], policy.action_space.shape[0]
    obs = rng.uniform(-1, 1, (n, obs_dim)).astype(np.float32)
    actions = rng.normal(0, 1, (n, act_dim)).astype(np.float32)
    with torch.no_grad():
        _, logp, _ = policy.evaluate_actions(torch.from_numpy(obs), torch.from_numpy(actions))
    old_logp = (logp.numpy() + rng.normal(0, 0.3, n)).astype(np.float32)  # ratios inside and outside the clip
    old_values = rng.normal(0, 1, n).astype(np.float32)
    adv = rng.normal(0.2, 1, n).astype(np.float32)
    ret = rng.normal(0, 1, n).astype(np.float32)
    return obs, actions, old_values, old_logp, adv, ret


def _sb3_loss(policy, batch, clip_range, clip_range_vf, normalize, ent_coef, vf_coef):
    """SB3 PPO.train's loss of one minibatch, by SB3's own evaluate_actions and torch ops."""
    obs, actions, old_values, old_logp, adv, ret = map(torch.from_numpy, batch)
    values, log_prob, entropy = policy.evaluate_actions(obs, actions)
    values = values.flatten()
    if normalize:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    ratio = torch.exp(log_prob - old_logp)
    pl = -torch.min(adv * ratio, adv * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)).mean()
    pred = values if clip_range_vf is None else old_values + torch.clamp(values - old_values, -clip_range_vf, clip_range_vf)
    vl = F.mse_loss(ret, pred)
    el = -torch.mean(entropy)
    return pl + ent_coef * el + vf_coef * vl, (pl, vl, el)


@pytest.mark.parametrize("opts", [
    dict(clip_range=0.2, clip_range_vf=None, normalize=True, ent_coef=0.0, vf_coef=0.5),
    dict(clip_range=0.1, clip_range_vf=0.3, normalize=False, ent_coef=0.01, vf_coef=0.7),
])  # fmt: skip
@pytest.mark.parametrize("impl,net_arch,n", [
    ("numpy", None, 96), ("c", None, 96),
    # other depths and widths (the C spec's generic layers; no further actor layer; a batch of 250
    # and widths that leave edges in every block of 6 rows by 16 columns)
    ("numpy", dict(pi=[32, 16, 8], vf=[24]), 250), ("c", dict(pi=[32, 16, 8], vf=[24]), 250),
    ("c", dict(pi=[20], vf=[40, 17]), 7),
])  # fmt: skip
def test_fused_loss_and_gradient_match_torch_autograd(opts, impl, net_arch, n):
    model = _model(**({"policy_kwargs": {"net_arch": net_arch}} if net_arch else {}))
    p = model.policy
    with torch.no_grad():
        p.log_std.copy_(torch.tensor([0.1, -0.3, 0.2, 0.0, -0.5]))  # unequal σ: the log σ gradient is checked
    batch = _batch(p, n=n)
    loss, (pl, vl, el) = _sb3_loss(p, batch, **opts)
    p.optimizer.zero_grad()
    loss.backward()
    want = np.concatenate([q.grad.numpy().ravel() for q in p.parameters()])
    upd = UPDATES[impl](p, p.optimizer)
    out = upd.loss_and_grad(*batch, opts["clip_range"], opts["clip_range_vf"], opts["normalize"], opts["ent_coef"],
                            opts["vf_coef"])  # fmt: skip
    assert out["policy_loss"] == pytest.approx(pl.item(), rel=1e-5, abs=1e-6)
    assert out["value_loss"] == pytest.approx(vl.item(), rel=1e-5)
    assert out["entropy_loss"] == pytest.approx(el.item(), rel=1e-5)
    assert out["loss"] == pytest.approx(loss.item(), rel=1e-5, abs=1e-6)
    got = np.concatenate([upd.flat.take(upd.flat.grad, q).numpy().ravel() for q in p.parameters()])
    assert np.abs(want).max() > 1e-3  # a gradient worth comparing
    np.testing.assert_allclose(got, want, rtol=2e-4, atol=2e-6 * np.abs(want).max())


@IMPLS
def test_fused_clip_and_adam_match_torch(impl):
    """Two steps (the second with Adam moments and bias corrections of step 2) against
    clip_grad_norm_ and torch's Adam on the same gradients; then the state written back."""
    model = _model()
    p, opt = model.policy, model.policy.optimizer
    ref = _model()
    ref.policy.load_state_dict(p.state_dict())
    upd = UPDATES[impl](p, opt)
    for seed in (0, 1):
        batch = _batch(p, seed=seed)
        upd.loss_and_grad(*batch, 0.2, None, True, 0.0, 0.5)
        upd.clip_and_step(0.5)
        loss, _ = _sb3_loss(ref.policy, batch, 0.2, None, True, 0.0, 0.5)
        ref.policy.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(ref.policy.parameters(), 0.5)
        ref.policy.optimizer.step()
    upd.finish()
    for (k, a), b in zip(p.state_dict().items(), ref.policy.state_dict().values()):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-4, atol=1e-6, err_msg=k)
    s_f, s_r = opt.state_dict()["state"], ref.policy.optimizer.state_dict()["state"]
    for i in s_r:
        assert float(s_f[i]["step"]) == float(s_r[i]["step"]) == 2.0
        for name in ("exp_avg", "exp_avg_sq"):  # cancellation: tolerance relative to the tensor's largest moment
            a, b = s_f[i][name].numpy(), s_r[i][name].numpy()
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4 * np.abs(b).max(), err_msg=f"{i} {name}")


@IMPLS
def test_fused_policy_step_matches_sb3s(impl):
    """Same torch generator state → the same noise draw; actions, values and log-densities agree."""
    model = _model()
    p = model.policy
    obs = np.random.default_rng(3).uniform(-1, 1, (4, p.observation_space.shape[0])).astype(np.float32)
    torch.manual_seed(7)
    actions, values, logp = POLICIES[impl](p)(obs)
    torch.manual_seed(7)
    with torch.no_grad():
        a_ref, v_ref, l_ref = p(torch.from_numpy(obs))
    np.testing.assert_allclose(actions, a_ref.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(values, v_ref.numpy().ravel(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(logp, l_ref.numpy(), rtol=1e-5, atol=1e-5)


def _no_sb3_loops(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the numpy path fell back to SB3's own loop")

    monkeypatch.setattr(OnPolicyAlgorithm, "collect_rollouts", refuse)
    monkeypatch.setattr(PPO, "train", refuse)
    monkeypatch.setattr(smdp, "_Actor", refuse)  # the exact (sb3) fast paths' policy step and Adam
    monkeypatch.setattr(smdp, "_AdamStep", refuse)


@IMPLS
@pytest.mark.parametrize("kind", ["coverage", "splatrl"])
def test_fused_training_is_deterministic_and_loads_in_stock_sb3(kind, impl, tmp_path, monkeypatch):
    make = make_env_factory(SHORT, kind)
    cfg = PPOConfig.default(total_timesteps=1536, n_envs=3, n_steps=128, batch_size=96, n_epochs=3,
                            implementation=impl)  # fmt: skip
    digests, models = [], []
    for i in range(2):
        with monkeypatch.context() as m:
            _no_sb3_loops(m)
            model, curve, _ = train_policy(make, cfg, seed=3, progress_bar=False)
        assert model._numpy_path() and fused_layers(model.policy) is not None
        save_policy(model, tmp_path / f"{i}.zip")
        digests.append(hashlib.sha256((tmp_path / f"{i}.zip").read_bytes()).hexdigest())
        models.append(model)
    assert digests[0] == digests[1]
    assert models[0].implementation == impl
    assert curve["event_time_limit"].sum() > 0  # the truncation bootstrap ran
    opt_state = models[0].policy.optimizer.state_dict()["state"]
    assert float(opt_state[0]["step"]) == 4 * 4 * 3  # rollouts × minibatches × epochs, written back
    loaded = PPO.load(tmp_path / "0.zip", device="cpu")
    obs = make().reset(seed=11)[0]
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], models[0].predict(obs, deterministic=True)[0])
    # it learnt: the weights moved from the same seed's initial ones
    init = SMDPPPO("MlpPolicy", DummyVecEnv([make]), beta=1e-4, seed=3, device="cpu")
    moved = [not torch.equal(a, b) for a, b in zip(models[0].policy.state_dict().values(),
                                                   init.policy.state_dict().values())]  # fmt: skip
    assert all(moved)


def test_sb3_implementation_keeps_sb3s_arithmetic():
    """``implementation="sb3"`` never enters the fused paths; an unknown name is refused."""
    assert not _model(implementation="sb3")._numpy_path()
    assert _model()._numpy_path() and _model(implementation="c")._numpy_path()
    with pytest.raises(ValueError, match="implementation must be one of"):
        _model(implementation="jax")
