"""Coverage baseline: Fibonacci waypoints, the view/Sun inspection rule, initial coverage, coverage reward."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import splatrl.env as E
from splatrl.orbit import sun_direction_body


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rot_about_y(v, deg):
    a = math.radians(deg)
    r = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    return r @ v


def test_fibonacci_waypoints_are_unit_and_even():
    w = E.fibonacci_waypoints(100)
    assert w.shape == (100, 3)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0)
    assert np.linalg.norm(w.mean(axis=0)) < 0.02
    d = np.arccos(np.clip(w @ w.T, -1, 1)) + 10 * np.eye(100)
    nn = d.min(axis=1)
    assert nn.min() > 0.5 * nn.max()  # no clumping: nearest-neighbour spacing within a factor 2
    with pytest.raises(ValueError, match="waypoints"):
        E.fibonacci_waypoints(0)


# The paper's rule (as config/config.yaml states it): 100 waypoints, view within 30 deg, Sun within 60 deg.
RULE = E.CoverageConfig.default(n_waypoints=100, view_angle_deg=30.0, sun_angle_deg=60.0)


@pytest.mark.parametrize(
    "view_deg, sun_deg, hit", [(0, 0, True), (29.9, 0, True), (30.1, 0, False), (0, 59.9, True), (0, 60.1, False)]
)
def test_inspection_rule_angles(view_deg, sun_deg, hit):
    normal = np.array([[1.0, 0.0, 0.0]])
    view = rot_about_y(normal[0], view_deg)[None]
    sun = rot_about_y(normal[0], -sun_deg)[None]
    assert E.inspected_by(view, sun, normal, RULE)[0, 0] == hit


def test_inspection_rule_angles_are_configurable():
    cfg = E.CoverageConfig.default(view_angle_deg=45.0, sun_angle_deg=80.0)
    normal = np.array([[0.0, 0.0, 1.0]])
    view = rot_about_y(normal[0], 40.0)[None]
    sun = rot_about_y(normal[0], 75.0)[None]
    assert not E.inspected_by(view, sun, normal, RULE)[0, 0]
    assert E.inspected_by(view, sun, normal, cfg)[0, 0]


def reference_initial_coverage(view_dirs, sun_dirs, eclipse, n=100, view_deg=30.0, sun_deg=60.0):
    """Loop-by-loop statement of the rule: angles, not dot products."""
    normals = E.fibonacci_waypoints(n)
    out = np.zeros(n, bool)
    for v, s, ecl in zip(view_dirs, sun_dirs, eclipse):
        if ecl:
            continue
        for j, nrm in enumerate(normals):
            a_view = math.degrees(math.acos(np.clip(nrm @ v, -1, 1)))
            a_sun = math.degrees(math.acos(np.clip(nrm @ s, -1, 1)))
            out[j] |= a_view <= view_deg and a_sun <= sun_deg
    return out


def test_initial_coverage_matches_reference_and_ignores_eclipse():
    rng = np.random.default_rng(0)
    nu = rng.uniform(0, 2 * np.pi, 60)
    views = unit(rng.normal(size=(60, 3)))
    suns = sun_direction_body(nu, 0.0, 0.0)
    eclipse = rng.random(60) < 0.4
    got = E.initial_coverage(views, suns, eclipse, RULE)
    np.testing.assert_array_equal(got, reference_initial_coverage(views, suns, eclipse))
    assert 0 < got.sum() < 100
    assert not E.initial_coverage(views, suns, np.ones(60, bool), RULE).any()
    assert not E.initial_coverage(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool), RULE).any()
    ds = SimpleNamespace(view_dirs=views, sun_dirs=suns, eclipse=eclipse)
    np.testing.assert_array_equal(E.initial_coverage_from_views(ds, RULE), got)
    with pytest.raises(ValueError, match="eclipse"):
        E.initial_coverage(views, suns, eclipse[:10], RULE)


def test_high_latitude_waypoints_need_an_out_of_plane_sun():
    # docs/conventions.md: with the Sun in the orbital plane, waypoints above 60° latitude never pass the 60° test.
    nu = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    views = E.fibonacci_waypoints(100)
    v = np.repeat(views, len(nu), axis=0)  # every waypoint seen head-on under every Sun
    s = np.tile(sun_direction_body(nu, 0.0, 0.0), (100, 1))
    got = E.initial_coverage(v, s, np.zeros(len(v), bool), RULE)
    lat = np.degrees(np.arcsin(views[:, 2]))
    assert not got[np.abs(lat) > 60.0].any() and got[np.abs(lat) < 59.0].all()


def test_coverage_reward_is_fraction_newly_inspected():
    env = E.CoverageInspectionEnv(config=E.EnvConfig.default(novelty_deg=0.0), coverage=RULE)
    obs, _ = env.reset(options={"state": [100.0, 0.0, 0.0, 0.0, -2 * env.n * 100.0, 0.0], "true_anomaly": 0.0})
    assert obs.shape == (114,) and not obs[14:].any()
    _, reward, _, _, info = env.step(np.array([0, 0, 0, -1, 1], np.float32))
    cap = info["capture"]
    want = E.inspected_by(cap["view_dir"][None], cap["sun_dir"][None], env.waypoints, RULE)[0]
    assert cap["success"] and cap["waypoints_new"] == want.sum() > 0
    assert reward == pytest.approx(want.sum() / 100)
    obs, reward2, _, _, info = env.step(np.array([0, 0, 0, -1, 1], np.float32))
    # 10 s later the view has barely moved: almost nothing new, and never a waypoint counted twice.
    assert info["capture"]["waypoints_new"] <= 2 and reward2 == pytest.approx(info["capture"]["waypoints_new"] / 100)
    np.testing.assert_array_equal(obs[14:], env.inspected.astype(np.float32))
    assert env.inspected.sum() == cap["waypoints_new"] + info["capture"]["waypoints_new"]


def test_initial_inspected_is_restored_each_reset_and_not_rewarded():
    env0 = E.CoverageInspectionEnv(coverage=RULE)
    state = {"state": [100.0, 0.0, 0.0, 0.0, -2 * env0.n * 100.0, 0.0], "true_anomaly": 0.0}
    env0.reset(options=state)
    env0.step(np.array([0, 0, 0, -1, 1], np.float32))
    seen = env0.inspected.copy()  # what a capture from +x under a zenith Sun inspects
    init = seen.copy()
    init[np.flatnonzero(seen)[0]] = False  # leave one of them uninspected
    env = E.CoverageInspectionEnv(coverage=RULE, initial_inspected=init)
    obs, _ = env.reset(options=state)
    np.testing.assert_array_equal(obs[14:], init.astype(np.float32))
    _, reward, _, _, info = env.step(np.array([0, 0, 0, -1, 1], np.float32))
    assert info["capture"]["waypoints_new"] == 1 and reward == pytest.approx(0.01)
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs[14:], init.astype(np.float32))
    with pytest.raises(ValueError, match="initial_inspected"):
        E.CoverageInspectionEnv(coverage=RULE, initial_inspected=np.ones(50, bool))


def test_coverage_config_from_dict():
    cfg = E.CoverageConfig.from_dict({"n_waypoints": 50, "view_angle_deg": 30.0, "sun_angle_deg": 70})
    env = E.CoverageInspectionEnv(coverage=cfg)
    assert env.observation_space.shape == (64,)
    with pytest.raises(ValueError, match="unknown key"):
        E.CoverageConfig.from_dict({"waypoints": 10})
    with pytest.raises(ValueError, match="'coverage.view_angle_deg': missing key"):
        E.CoverageConfig.from_dict({"n_waypoints": 50, "sun_angle_deg": 70})
    with pytest.raises(ValueError, match="view_angle_deg"):
        E.CoverageConfig.default(view_angle_deg=0.0)
