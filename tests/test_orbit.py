"""splatrl.orbit: HCW state transition against numerical integration, Sun direction, eclipse."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from splatrl.config import ConfigError
from splatrl.orbit import (
    MU_EARTH,
    R_EARTH,
    OrbitConfig,
    eclipse_fraction,
    eclipse_intervals,
    in_eclipse,
    mean_motion,
    propagate,
    stm,
    sun_direction_body,
)

N400 = mean_motion(400e3)


def cw_rhs(n):
    def f(_t, s):
        x, y, z, vx, vy, vz = s
        return [vx, vy, vz, 3 * n * n * x + 2 * n * vy, -2 * n * vx, -n * n * z]

    return f


def test_mean_motion_400km():
    r = 6378137.0 + 400e3
    assert N400 == pytest.approx(math.sqrt(MU_EARTH / r**3), rel=1e-12)
    assert 2 * math.pi / N400 == pytest.approx(5553.6, abs=0.5)  # 92.6 min period


@pytest.mark.parametrize("dt", [10.0, 300.0, -450.0, 5553.0, 3 * 5553.0])
def test_stm_matches_numerical_integration(dt):
    rng = np.random.default_rng(1)
    x0 = np.concatenate([rng.uniform(-200, 200, 3), rng.uniform(-0.3, 0.3, 3)])
    sol = solve_ivp(cw_rhs(N400), (0.0, dt), x0, rtol=1e-11, atol=1e-11, method="DOP853")
    ref = sol.y[:, -1]
    got = stm(N400, dt) @ x0
    np.testing.assert_allclose(got[:3], ref[:3], atol=1e-5)  # metres
    np.testing.assert_allclose(got[3:], ref[3:], atol=1e-8)  # m/s


def test_stm_group_property_and_identity():
    np.testing.assert_allclose(stm(N400, 0.0), np.eye(6), atol=1e-15)
    np.testing.assert_allclose(stm(N400, 700.0), stm(N400, 300.0) @ stm(N400, 400.0), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(stm(N400, -250.0) @ stm(N400, 250.0), np.eye(6), atol=1e-9)


def test_propagate_batches_and_per_state_dt():
    rng = np.random.default_rng(2)
    states = rng.normal(size=(5, 6)) * [100, 100, 100, 0.1, 0.1, 0.1]
    dts = rng.uniform(0, 1000, 5)
    per = propagate(states, dts, N400)
    for s, t, p in zip(states, dts, per):
        np.testing.assert_allclose(p, stm(N400, t) @ s, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(propagate(states, 100.0, N400), states @ stm(N400, 100.0).T)
    assert stm(N400, np.zeros((2, 3))).shape == (2, 3, 6, 6)
    with pytest.raises(ValueError, match="state"):
        propagate(np.zeros(5), 1.0, N400)
    with pytest.raises(ValueError, match="mean motion"):
        stm(0.0, 1.0)


def test_drift_free_condition_is_periodic():
    x0 = np.array([30.0, 50.0, 10.0, 0.02, -2 * N400 * 30.0, 0.01])
    np.testing.assert_allclose(propagate(x0, 2 * math.pi / N400, N400), x0, atol=1e-8)


def test_sun_direction_body_rotates_with_true_anomaly():
    lam, beta = 0.4, 0.3
    for nu in np.linspace(0, 2 * np.pi, 7):
        # Inertial Sun and LVLH axes written out independently of the module's closed form.
        sun_i = np.array([np.cos(beta) * np.cos(lam), np.cos(beta) * np.sin(lam), np.sin(beta)])
        xh = np.array([np.cos(nu), np.sin(nu), 0.0])
        zh = np.array([0.0, 0.0, 1.0])
        yh = np.cross(zh, xh)
        want = np.array([sun_i @ xh, sun_i @ yh, sun_i @ zh])
        np.testing.assert_allclose(sun_direction_body(nu, lam, beta), want, atol=1e-12)
    s = sun_direction_body(np.linspace(0, 6, 50), 0.0, 0.0)
    np.testing.assert_allclose(np.linalg.norm(s, axis=-1), 1.0)
    np.testing.assert_allclose(sun_direction_body(0.0, 0.0, 0.0), [1.0, 0.0, 0.0], atol=1e-15)  # zenith at ν = λ


def test_eclipse_fraction_and_entry_exit():
    frac = eclipse_fraction(400e3, 0.0)
    assert 0.37 < frac < 0.40  # docs/conventions.md: ≈ 0.39 at 400 km, Sun in plane
    entry, exit_ = eclipse_intervals(400e3, 0.0, 0.0)
    assert entry < math.pi < exit_  # centred on the anti-Sun point
    assert exit_ - entry == pytest.approx(2 * math.pi * frac)
    eps = 1e-7
    assert not in_eclipse(entry - eps, 400e3, 0.0, 0.0) and in_eclipse(entry + eps, 400e3, 0.0, 0.0)
    assert in_eclipse(exit_ - eps, 400e3, 0.0, 0.0) and not in_eclipse(exit_ + eps, 400e3, 0.0, 0.0)
    # Entry/exit geometry: at the shadow boundary the target is exactly R_E from the Sun line.
    r = R_EARTH + 400e3
    assert r * math.sin(entry - math.pi) == pytest.approx(-R_EARTH, rel=1e-9)
    nu = np.linspace(0, 2 * np.pi, 200001)
    assert in_eclipse(nu, 400e3, 0.0, 0.0).mean() == pytest.approx(frac, abs=1e-4)
    # Entry/exit times of a target starting at ν0 = 0: t = ν / n.
    t = nu / N400
    ecl = in_eclipse(nu, 400e3, 0.0, 0.0)
    assert t[np.argmax(ecl)] == pytest.approx(entry / N400, abs=t[1])


def test_eclipse_with_sun_out_of_plane():
    beta = math.radians(40.0)
    nu = np.linspace(0, 2 * np.pi, 100001)
    assert in_eclipse(nu, 400e3, 0.3, beta).mean() == pytest.approx(eclipse_fraction(400e3, beta), abs=1e-4)
    assert eclipse_fraction(400e3, beta) < eclipse_fraction(400e3, 0.0)
    assert eclipse_intervals(400e3, 0.0, math.radians(75.0)) is None  # beyond the critical beta angle
    assert not in_eclipse(nu, 400e3, 0.0, math.radians(75.0)).any()


def test_orbit_config_validates():
    assert OrbitConfig.default() == OrbitConfig(altitude_m=400e3, sun_longitude_deg=0.0, sun_elevation_deg=0.0)
    cfg = OrbitConfig.default(sun_longitude_deg=90)
    assert cfg.sun_longitude == pytest.approx(math.pi / 2)
    with pytest.raises(ConfigError, match="orbit.altitude"):
        OrbitConfig.from_dict({"altitude": 1.0})
    with pytest.raises(ConfigError, match="'orbit.sun_elevation_deg': missing key"):
        OrbitConfig.from_dict({"altitude_m": 400e3, "sun_longitude_deg": 0.0})
    with pytest.raises(ValueError, match="sun_elevation_deg"):
        OrbitConfig.default(sun_elevation_deg=100.0)
    with pytest.raises(ValueError, match="altitude_m"):
        OrbitConfig.default(altitude_m=-5.0)
