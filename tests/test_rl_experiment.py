"""Pieces of the experiment stages: random control views, image measures, overlaps, the coverage
reach, the rollout completion rule, the NaN guard of training, and a short real training run."""

import math

import gymnasium as gym
import numpy as np
import pytest

from splatrl.config import deep_update, default_config
from splatrl.core.guards import NonFiniteError
from splatrl.env.coverage import fibonacci_waypoints
from splatrl.orbit.config import OrbitConfig
from splatrl.orbit.sun import in_eclipse
from splatrl.rl.captures import angular_overlap, image_measures
from splatrl.rl.config import PPOConfig
from splatrl.rl.train import evaluate, make_env_factory, random_policy, reachable_waypoints, train_policy
from splatrl.rl.controls import random_views
from splatrl.stages.rollout import _policy_with_completion_rule, check_budget


def test_random_views_are_lit_mutually_novel_and_seeded():
    orbit = OrbitConfig.default()
    a = random_views(31, 10.0, orbit, seed=3)
    v = a[["view_x", "view_y", "view_z"]].to_numpy()
    assert len(a) == 31 and np.allclose(np.linalg.norm(v, axis=1), 1.0)
    cos = v @ v.T - 2 * np.eye(31)
    assert cos.max() <= math.cos(math.radians(10.0)) + 1e-12
    assert not in_eclipse(a["true_anomaly"].to_numpy(), orbit.altitude_m, orbit.sun_longitude, orbit.sun_elevation).any()
    assert a.equals(random_views(31, 10.0, orbit, seed=3)) and not a.equals(random_views(31, 10.0, orbit, seed=4))
    with pytest.raises(RuntimeError, match="mutually novel"):
        random_views(31, 80.0, orbit, seed=0, max_draws=500)  # 31 views 80° apart do not fit on a sphere


def test_image_measures_count_lit_and_wing_pixels():
    mask = np.zeros((4, 4), bool)
    mask[:2] = True  # 8 target pixels
    face = np.where(mask, 0, -1)
    face[0, :2] = 1  # 2 of them on face 1, the wing
    lit = np.zeros((4, 4), bool)
    lit[0, :3] = True  # 3 lit pixels, 2 of them on the wing
    rgb = np.zeros((4, 4, 3))
    rgb[lit] = 0.8
    m = image_measures({"mask": mask, "lit": lit, "face": face, "rgb": rgb}, wing_faces=np.array([False, True]))
    assert m["lit_fraction"] == pytest.approx(3 / 8) and m["mean_brightness"] == pytest.approx(0.8 * 3 / 8)
    assert m["wing_fraction"] == pytest.approx(2 / 8) and m["wing_lit_fraction"] == pytest.approx(1.0)


def test_angular_overlap():
    a = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    b = np.array([[math.cos(math.radians(10)), math.sin(math.radians(10)), 0.0]])
    assert angular_overlap(a, b, 15.0) == 0.5 and angular_overlap(a, b, 5.0) == 0.0 and angular_overlap(a, b[:0]) == 0.0


def test_reachable_waypoints_follow_the_sun_rule():
    reach = reachable_waypoints(default_config())  # the paper's rule: 30 deg view, 60 deg Sun
    z = fibonacci_waypoints(100)[:, 2]
    # Sun in the orbital plane: n·s >= cos 60° needs a horizontal component >= 0.5, |z| <= 0.866.
    assert not reach[np.abs(z) > math.sin(math.radians(60)) + 1e-9].any()
    assert reach[np.abs(z) < 0.5].mean() > 0.9
    looser = reachable_waypoints(deep_update(default_config(), {"coverage": {"sun_angle_deg": 89.0}}))
    assert looser.sum() > reach.sum()


class _Clock:
    time_s = 0.0


class _FixedModel:
    def predict(self, obs, deterministic=True):
        return np.array([0.1, 0.2, 0.3, 0.0, -1.0], np.float32), None


def test_completion_rule_forces_the_capture_command_after_the_time_limit():
    env = _Clock()
    act = _policy_with_completion_rule(_FixedModel(), env, time_limit_s=100.0)
    assert act(None)[4] == -1.0  # the policy's own command before the limit
    env.time_s = 100.0
    a = act(None)
    assert a[4] == 1.0 and np.allclose(a[:4], [0.1, 0.2, 0.3, 0.0], atol=1e-7)  # manoeuvre unchanged


class _NaNEnv(gym.Env):
    observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (5,), np.float32)
    period_s = 100.0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), float("nan"), False, False, {"tau": 10.0}


def test_training_stops_on_a_non_finite_reward():
    cfg = PPOConfig.default(**{"total_timesteps": 64, "n_envs": 1, "n_steps": 32, "batch_size": 32, "n_epochs": 1})
    with pytest.raises(NonFiniteError, match="reward"):
        train_policy(_NaNEnv, cfg, seed=0, progress_bar=False)


@pytest.mark.slow
def test_a_short_training_beats_random_on_the_splatrl_env():
    make_env = make_env_factory(default_config(), "splatrl")  # the built-in synthetic reward map
    cfg = PPOConfig.default(**{"total_timesteps": 16384, "eval_episodes": 4})
    model, curve, _ = train_policy(make_env, cfg, seed=0, progress_bar=False)
    assert list(curve["timesteps"]) == sorted(curve["timesteps"]) and len(curve) >= 4
    env = make_env()
    trained = evaluate(env, model, 4, seed=777)
    rand = evaluate(env, random_policy(777), 4, seed=777, deterministic=False)
    assert trained["mean_captures"] > rand["mean_captures"] + 3
    assert sum(trained["events"].values()) == 4


def test_policy_training_is_byte_reproducible(tmp_path):
    """Two trainings with one seed on CPU: the same weights and the same policy.zip bytes."""
    import hashlib

    from stable_baselines3 import PPO

    from splatrl.rl.train import save_policy

    make_env = make_env_factory(default_config(), "coverage")
    cfg = PPOConfig.default(**{"total_timesteps": 2048, "n_steps": 256, "batch_size": 256, "n_epochs": 2})
    digests = []
    for run in ("a", "b"):
        # each run logs to its own folder, as each job does to its own temporary one
        model, curve, _ = train_policy(make_env, cfg, seed=5, progress_bar=False, tensorboard_dir=tmp_path / f"tb-{run}")
        save_policy(model, tmp_path / f"{run}.zip")
        digests.append(hashlib.sha256((tmp_path / f"{run}.zip").read_bytes()).hexdigest())
    assert digests[0] == digests[1]
    import zipfile

    # another process (e.g. the job under SLURM) has other memory addresses: none are in the file
    data = zipfile.ZipFile(tmp_path / "a.zip").read("data")
    assert b" at 0x" not in data and b"<function ActorCriticPolicy.forward>" in data
    # nor the kernel build or C library (another machine with the same environment has others)
    import platform

    info = zipfile.ZipFile(tmp_path / "a.zip").read("system_info.txt").decode()
    assert platform.release() not in info and "glibc" not in info and "- OS: Linux\n" in info
    assert "- Stable-Baselines3: " in info and "- PyTorch: " in info
    loaded = PPO.load(tmp_path / "a.zip", device="cpu")
    obs = make_env().reset(seed=1)[0]
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_shortfall_rule_fails_or_records(capsys):
    check_budget(31, 31, "fail", "unused")  # the full budget passes either way
    with pytest.raises(RuntimeError, match=r"made 24 of 31.*no capture set is written \(rollout.shortfall: fail\)"):
        check_budget(24, 31, "fail", "made 24 of 31")
    check_budget(24, 31, "record", "made 24 of 31")
    assert "writing the 24 captures" in capsys.readouterr().out
    with pytest.raises(RuntimeError, match="record"):
        check_budget(0, 31, "record", "made 0 of 31")  # nothing to refine on
    from splatrl.config import ConfigError
    from splatrl.rl.config import RolloutConfig

    with pytest.raises(ConfigError, match="shortfall"):
        RolloutConfig.default(shortfall="ignore")
