"""Inspection sMDP: dynamics, action mapping, capture validity/novelty, budget, termination, API checks."""

import math

import gymnasium as gym
import numpy as np
import pytest

import splatrl.env as E
from splatrl.config import ConfigError
from splatrl.orbit import eclipse_intervals, propagate, stm, sun_direction_body

NO_CAPTURE = -1.0
CAPTURE = 1.0


def act(dv=(0.0, 0.0, 0.0), u_tau=-1.0, u_cap=NO_CAPTURE):
    return np.array([*dv, u_tau, u_cap], dtype=np.float32)


def reset_at(env, state, nu=0.0):
    obs, info = env.reset(seed=0, options={"state": np.asarray(state, float), "true_anomaly": nu})
    return obs, info


# Positions and velocities are unbounded by nature (the Box says so); gymnasium only advises.
@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value")
@pytest.mark.parametrize("env_id", [E.SPLATRL_ENV_ID, E.COVERAGE_ENV_ID])
def test_registered_and_pass_env_checkers(env_id):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make(env_id)
    gym_check(env.unwrapped, skip_render_check=True)
    sb3_check(env.unwrapped, warn=True)
    obs, _ = env.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)


def test_runs_under_sb3_vector_envs():
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    for vec_cls, kwargs in ((DummyVecEnv, {}), (SubprocVecEnv, {"start_method": "fork"})):
        venv = vec_cls([E.SplatRLInspectionEnv] * 2, **kwargs)
        venv.seed(0)
        obs = venv.reset()
        assert obs.shape == (2, 39)
        for _ in range(30):
            obs, rew, done, infos = venv.step(np.stack([venv.action_space.sample() for _ in range(2)]))
            assert np.all(np.isfinite(obs)) and rew.shape == (2,) and "tau" in infos[0]
        venv.close()


def test_observation_layout_and_scaling():
    env = E.SplatRLInspectionEnv()
    state = [100.0, -50.0, 25.0, 0.01, 0.02, -0.03]
    obs, info = reset_at(env, state, nu=1.0)
    np.testing.assert_allclose(obs[0:3], np.array(state[:3]) / 250.0, rtol=1e-6)
    np.testing.assert_allclose(obs[3:6], np.array(state[3:]) / (env.n * 250.0), rtol=1e-6)
    assert obs[6] == 0.0
    np.testing.assert_allclose(obs[7:9], [math.sin(1.0), math.cos(1.0)], rtol=1e-6)
    np.testing.assert_allclose(obs[9:12], sun_direction_body(1.0, 0.0, 0.0), atol=1e-6)
    assert obs[12] == 1.0 and obs[13] == 1.0  # 115 m, lit, nothing captured yet
    want = env.reward_map.coefficients(sun_direction_body(1.0, 0.0, 0.0)[None])[0] / math.sqrt(4 * math.pi)
    np.testing.assert_allclose(obs[14:39], want, atol=2e-4)  # nearest 0.1° table entry
    assert info["tau"] == 0.0 and info["capture"] is None and info["n_captures"] == 0


def test_step_propagates_hcw_after_impulse():
    env = E.SplatRLInspectionEnv()
    x0 = np.array([40.0, 80.0, -20.0, 0.01, -2 * env.n * 40.0, 0.02])
    reset_at(env, x0)
    a = act(dv=(0.6, -0.8, 0.0), u_tau=0.0)  # ‖a‖ = 1 → Δv = 0.1 m/s exactly
    _, _, term, trunc, info = env.step(a)
    tau = 10.0 + 0.5 * 290.0
    assert info["tau"] == pytest.approx(tau)
    np.testing.assert_allclose(info["delta_v"], [0.06, -0.08, 0.0], atol=1e-7)
    assert info["delta_v_used"] == pytest.approx(0.1, rel=1e-6)
    kicked = x0 + np.array([0, 0, 0, 0.06, -0.08, 0.0])
    np.testing.assert_allclose(env.state, propagate(kicked, tau, env.n), rtol=1e-6, atol=1e-6)
    assert info["time_s"] == pytest.approx(tau) and not term and not trunc
    assert info["true_anomaly"] == pytest.approx(env.n * tau)


def test_action_mapping_limits():
    env = E.SplatRLInspectionEnv()
    reset_at(env, [0.0, 100.0, 0.0, 0.0, 0.0, 0.0])
    _, _, _, _, info = env.step(act(dv=(1.0, 1.0, 1.0), u_tau=-1.0))
    assert np.linalg.norm(info["delta_v"]) == pytest.approx(0.1) and info["tau"] == pytest.approx(10.0)
    _, _, _, _, info = env.step(act(dv=(0.5, 0.0, 0.0), u_tau=1.0))
    assert np.linalg.norm(info["delta_v"]) == pytest.approx(0.05) and info["tau"] == pytest.approx(300.0)
    _, _, _, _, info = env.step(act(dv=(5.0, 0.0, 0.0), u_tau=7.0))  # out-of-box actions are clipped
    assert np.linalg.norm(info["delta_v"]) == pytest.approx(0.1) and info["tau"] == pytest.approx(300.0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([0, 0, 0, np.nan, 0]))
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(4))


def test_capture_is_evaluated_before_the_manoeuvre():
    env = E.SplatRLInspectionEnv()
    x0 = [0.0, 120.0, 0.0, 0.0, 0.0, 0.0]
    reset_at(env, x0)
    _, reward, _, _, info = env.step(act(dv=(1.0, 0.0, 0.0), u_tau=1.0, u_cap=CAPTURE))
    cap = info["capture"]
    np.testing.assert_allclose(cap["position"], x0[:3])
    np.testing.assert_allclose(cap["view_dir"], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(cap["sun_dir"], sun_direction_body(0.0, 0.0, 0.0))
    assert cap["valid"] and cap["novel"] and cap["success"] and cap["time_s"] == 0.0
    want = env.reward_map.reward(sun_direction_body(0.0, 0.0, 0.0)[None], np.array([[0.0, 1.0, 0.0]]))[0]
    assert reward == pytest.approx(want) and cap["reward"] == pytest.approx(want) and reward > 0
    assert info["n_captures"] == 1


@pytest.mark.parametrize(
    "range_m, valid", [(0.5 * (1.0 + 250.0), True), (250.0, True), (250.5, False), (1.05, True)]
)
def test_validity_range(range_m, valid):
    env = E.SplatRLInspectionEnv()
    obs, _ = reset_at(env, [0.0, range_m, 0.0, 0.0, 0.0, 0.0])
    assert obs[12] == float(valid)
    _, reward, _, _, info = env.step(act(u_cap=CAPTURE))
    assert info["capture"]["valid"] is valid and info["capture"]["success"] is valid
    assert (reward > 0) == valid


def test_validity_eclipse():
    env = E.SplatRLInspectionEnv()
    entry, exit_ = eclipse_intervals(400e3, 0.0, 0.0)
    obs, _ = reset_at(env, [0.0, 100.0, 0.0, 0.0, 0.0, 0.0], nu=0.5 * (entry + exit_))
    assert obs[12] == 0.0
    _, reward, _, _, info = env.step(act(u_cap=CAPTURE))
    assert not info["capture"]["valid"] and reward == 0.0 and info["n_captures"] == 0
    # Coasting out of the shadow makes captures valid again.
    env.reset(options={"state": [0.0, 100.0, 0.0, 0.0, 0.0, 0.0], "true_anomaly": exit_ - 5 * env.n})
    obs, *_ = env.step(act(u_tau=-1.0))  # 10 s later the target has left the shadow
    assert obs[12] == 1.0


def novelty_env(angle_deg):
    """Capture at view +y, then coast 10 s onto a direction ``angle_deg`` away (pure z oscillation)."""
    env = E.SplatRLInspectionEnv()
    tau = 10.0
    vz = 100.0 * math.tan(math.radians(angle_deg)) * env.n / math.sin(env.n * tau)
    reset_at(env, [0.0, 100.0, 0.0, 0.0, 0.0, vz])  # on the along-track axis: x, y stay put
    _, _, _, _, info = env.step(act(u_tau=-1.0, u_cap=CAPTURE))
    assert info["capture"]["success"]
    return env


@pytest.mark.parametrize("angle_deg, novel", [(9.9, False), (10.1, True)])
def test_novelty_threshold(angle_deg, novel):
    env = novelty_env(angle_deg)
    obs = env._obs()
    assert obs[13] == float(novel)
    _, reward, _, _, info = env.step(act(u_cap=CAPTURE))
    cap = info["capture"]
    assert math.degrees(math.acos(cap["view_dir"] @ [0.0, 1.0, 0.0])) == pytest.approx(angle_deg, abs=1e-6)
    assert cap["valid"] and cap["novel"] is novel and cap["success"] is novel
    assert info["n_captures"] == 1 + int(novel) and (reward > 0) == novel


def test_budget_terminates_at_the_last_capture():
    env = E.SplatRLInspectionEnv(config=E.EnvConfig.default(budget=3, novelty_deg=0.0))
    reset_at(env, [0.0, 100.0, 0.0, 0.0, 0.0, 0.0])
    for k in range(1, 4):
        obs, _, term, trunc, info = env.step(act(u_cap=CAPTURE))
        assert obs[6] == pytest.approx(k / 3) and info["n_captures"] == k
        assert term == (k == 3) and not trunc
    assert info["event"] == "budget" and info["tau"] == 0.0
    np.testing.assert_allclose(info["delta_v"], 0.0)


def test_collision_inside_a_coast_is_caught():
    env = E.SplatRLInspectionEnv()
    # Aim the free HCW path from 40 m through the target centre at t* = 78 s: between the 30 s
    # samples and long before the 300 s coast ends.
    x0, t_star = np.array([0.0, 40.0, 0.0]), 78.0
    phi = stm(env.n, t_star)
    v0 = np.linalg.solve(phi[:3, 3:], -phi[:3, :3] @ x0)
    reset_at(env, [*x0, *v0])
    _, reward, term, trunc, info = env.step(act(u_tau=1.0))
    assert term and not trunc and info["event"] == "collision"
    assert reward == pytest.approx(-env.cfg.collision_penalty)
    # Entry into the 1 m sphere from a fine sampling of the exact path.
    ts = np.linspace(0.0, t_star, 78001)
    ranges = np.linalg.norm(propagate(np.broadcast_to([*x0, *v0], (ts.size, 6)), ts, env.n)[:, :3], axis=1)
    t_entry = ts[np.argmax(ranges <= 1.0)]
    assert info["tau"] == pytest.approx(t_entry, abs=0.05)
    assert np.linalg.norm(env.state[:3]) == pytest.approx(1.0, abs=0.01)


def test_coast_samples_off_checks_only_the_end():
    env = E.SplatRLInspectionEnv(config=E.EnvConfig.default(coast_check_dt_s=0.0))
    reset_at(env, [0.0, 100.0, 0.0, 0.0, 0.0, 0.0])
    _, _, term, _, info = env.step(act(u_tau=1.0))
    assert not term and info["tau"] == pytest.approx(300.0)


def test_escape_and_penalty_config():
    env = E.CoverageInspectionEnv(config=E.EnvConfig.default(escape_penalty=2.5))
    reset_at(env, [0.0, 990.0, 0.0, 0.0, 0.5, 0.0])
    _, reward, term, _, info = env.step(act(u_tau=1.0))
    assert term and info["event"] == "escape" and reward == pytest.approx(-2.5)
    assert np.linalg.norm(env.state[:3]) > 1000.0 and info["tau"] <= 30.0


def test_truncation_after_ten_orbits():
    env = E.SplatRLInspectionEnv()
    reset_at(env, [0.0, 100.0, 0.0, 0.0, 0.0, 0.0])  # an along-track equilibrium: never leaves
    steps, trunc = 0, False
    while not trunc:
        _, _, term, trunc, info = env.step(act(u_tau=1.0))
        assert not term
        steps += 1
    assert info["event"] == "time_limit"
    assert info["time_s"] >= 10 * env.period_s > info["time_s"] - 300.0
    assert steps == math.ceil(10 * env.period_s / 300.0)


def test_initial_distribution():
    env = E.SplatRLInspectionEnv(config=E.EnvConfig.default(init_velocity_sigma_mps=0.0))
    r, nus, drift = [], [], []
    for seed in range(400):
        _, info = env.reset(seed=seed)
        s = env.state
        r.append(np.linalg.norm(s[:3]))
        nus.append(info["true_anomaly"])
        drift.append(s[4] + 2 * env.n * s[0])
    r = np.array(r)
    assert r.min() >= 8.0 and r.max() <= 250.0
    # Uniform in volume: P(r < R) = (R³ - 8³) / (250³ - 8³); the median is at ≈ 198 m.
    assert np.median(r) == pytest.approx(((250.0**3 + 8.0**3) / 2) ** (1 / 3), rel=0.05)
    assert np.allclose(drift, 0.0)  # drift-free mean, no noise
    assert 0.0 <= min(nus) and max(nus) < 2 * math.pi and np.std(nus) > 1.5
    obs1, _ = env.reset(seed=7)
    obs2, _ = env.reset(seed=7)
    np.testing.assert_array_equal(obs1, obs2)


def test_bad_config_and_options_are_named():
    with pytest.raises(ConfigError, match="env.r_inspect"):
        E.SplatRLInspectionEnv(config={"r_inspect": 100})
    with pytest.raises(ValueError, match="r_keepin_m"):
        E.EnvConfig.default(r_keepin_m=100.0)
    with pytest.raises(ValueError, match="init_velocity"):
        E.EnvConfig.default(init_velocity="fast")
    env = E.SplatRLInspectionEnv()
    with pytest.raises(KeyError, match="velocity"):
        env.reset(options={"velocity": 1})
    with pytest.raises(ValueError, match="range 0.5"):
        env.reset(options={"state": [0.5, 0, 0, 0, 0, 0]})
    with pytest.raises(TypeError, match="reward_map"):
        E.SplatRLInspectionEnv(reward_map=object())


def test_run_episode_records_captures_and_trajectory():
    env = E.SplatRLInspectionEnv(config=E.EnvConfig.default(max_orbits=0.2))
    rng = np.random.default_rng(0)

    def policy(obs):
        return np.array([0.0, 0.0, 0.0, -0.5, 1.0 if rng.random() < 0.5 else -1.0], dtype=np.float32)

    res = E.run_episode(env, policy, seed=4, options={"state": [0, 100.0, 0, 0, 0, 0.01], "true_anomaly": 0.0},
                        dense_dt_s=20.0)  # fmt: skip
    assert res.event == "time_limit"
    assert len(res.decisions) >= 8 and res.decisions["tau"].sum() >= 0.2 * env.period_s
    assert set(E.rollout.ATTEMPT_COLUMNS) <= set(res.captures.columns)
    assert res.n_captures == int(res.captures["success"].sum()) > 0
    assert res.total_reward == pytest.approx(res.captures["reward"].sum())
    first = res.decisions.iloc[0]
    assert (first.x, first.y) == (0.0, 100.0)
    assert res.dense.shape[1] == 7 and res.dense[-1, 0] == pytest.approx(res.decisions["tau"].sum())
    np.testing.assert_allclose(res.dense[-1, 1:], res.final_state, atol=1e-6)


def test_run_episode_accepts_sb3_models():
    from stable_baselines3 import PPO

    env = E.CoverageInspectionEnv(config=E.EnvConfig.default(max_orbits=0.05))
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu")
    res = E.run_episode(env, model, seed=1)
    assert res.event in E.inspection.EVENTS and len(res.decisions) > 0
    assert res.captures.empty or "waypoints_new" in res.captures.columns


def test_make_inspection_env_from_project_config(base_config):
    from splatrl.config import deep_update

    cfg = deep_update(base_config, {"orbit": {"altitude_m": 500e3}, "env": {"budget": 5},
                                    "coverage": {"n_waypoints": 20}})  # fmt: skip
    cov = E.make_inspection_env(cfg, "coverage", initial_inspected=np.zeros(20, bool))
    assert isinstance(cov, E.CoverageInspectionEnv) and cov.observation_space.shape == (34,)
    assert cov.cfg.budget == 5 and cov.orbit_cfg.altitude_m == 500e3
    srl = E.make_inspection_env(base_config, "splatrl", reward_map=E.SyntheticRewardMap(lobe_weight=0.0))
    assert isinstance(srl, E.SplatRLInspectionEnv) and srl.cfg == E.EnvConfig.from_config(base_config)
    with pytest.raises(KeyError, match="coverage"):
        E.make_inspection_env({k: v for k, v in cfg.items() if k != "coverage"}, "coverage")
    with pytest.raises(ValueError, match="kind"):
        E.make_inspection_env(cfg, "ppo")
    with pytest.raises(ValueError, match="initial_inspected"):
        E.make_inspection_env(cfg, "splatrl", initial_inspected=np.zeros(20, bool))


@pytest.mark.parametrize("orbit", [{}, {"sun_longitude_deg": 40.0, "sun_elevation_deg": 20.0}])
def test_env_eclipse_and_sun_agree_with_orbit_module(orbit):
    from splatrl.orbit import OrbitConfig, in_eclipse

    env = E.SplatRLInspectionEnv(orbit=OrbitConfig.default(**orbit))
    oc = env.orbit_cfg
    for nu in np.linspace(0.0, 2 * np.pi, 97, endpoint=False):
        obs, _ = reset_at(env, [0.0, 100.0, 0.0, 0.0, 0.0, 0.0], nu=nu)
        lit = not in_eclipse(nu, oc.altitude_m, oc.sun_longitude, oc.sun_elevation)
        assert obs[12] == float(lit)
        np.testing.assert_allclose(obs[9:12], sun_direction_body(nu, oc.sun_longitude, oc.sun_elevation), atol=1e-6)


def test_default_prior_views_make_their_directions_not_novel():
    env = E.SplatRLInspectionEnv()
    env.default_prior_views = np.array([[0.0, 1.0, 0.0]])
    obs, _ = reset_at(env, [0.0, 120.0, 0.0, 0.0, 0.0, 0.0])  # looking along +y, already taken
    assert obs[13] == 0.0
    _, reward, _, _, info = env.step(act(u_cap=CAPTURE))
    assert not info["capture"]["novel"] and reward == 0.0 and info["n_captures"] == 0
    # A reset option overrides the default; an empty one clears it.
    obs, _ = env.reset(options={"state": [0.0, 120.0, 0.0, 0.0, 0.0, 0.0], "prior_views": np.zeros((0, 3))})
    assert obs[13] == 1.0


def test_default_start_replaces_the_random_shell():
    from splatrl.env.inspection import SplatRLInspectionEnv

    env = SplatRLInspectionEnv(E.EnvConfig.default(init_velocity_sigma_mps=0.01))
    start = np.array([30.0, -40.0, 5.0, 0.0, 0.01, 0.0])
    env.default_start = (start, 1.25)
    vels = []
    for seed in range(4):
        env.reset(seed=seed)
        np.testing.assert_array_equal(env.state[:3], start[:3])  # the position as given
        assert env.true_anomaly == pytest.approx(1.25)
        vels.append(env.state[3:] - start[3:])
    vels = np.array(vels)
    assert np.all(np.abs(vels) < 0.05) and len({tuple(v) for v in vels.round(12)}) == 4  # noise, per seed
    env.reset(seed=0, options={"true_anomaly": 0.5})
    assert env.true_anomaly == pytest.approx(0.5)
    env.reset(seed=0, options={"state": [0.0, 120.0, 0.0, 0.0, 0.0, 0.0]})
    np.testing.assert_array_equal(env.state, [0.0, 120.0, 0.0, 0.0, 0.0, 0.0])  # an explicit state wins
    env.default_start = None
    env.reset(seed=0)
    assert not np.allclose(env.state[:3], start[:3])
