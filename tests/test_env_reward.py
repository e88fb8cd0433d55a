"""Splat-RL reward: the RewardMap interface, the built-in synthetic SH field, eq. (14) in the env."""

import math

import numpy as np
import pytest

import splatrl.env as E
from splatrl.orbit import sun_direction_body
from splatrl.core.sh import real_sh_basis


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def sphere_quadrature(n_theta=40, n_phi=80):
    """Gauss–Legendre in cos θ × uniform φ: exact for band-limited integrands of low degree."""
    t, w = np.polynomial.legendre.leggauss(n_theta)
    phi = np.arange(n_phi) * 2 * np.pi / n_phi
    ct, ph = np.meshgrid(t, phi, indexing="ij")
    st = np.sqrt(1 - ct**2)
    dirs = np.stack([st * np.cos(ph), st * np.sin(ph), ct], -1).reshape(-1, 3)
    weights = np.repeat(w, n_phi) * (2 * np.pi / n_phi)
    return dirs, weights


class ConstantField:
    """A RewardMap whose field is a constant ``value`` on the sphere (only the l = 0 coefficient)."""

    def __init__(self, value):
        self.value = value
        self.calls = 0

    def coefficients(self, sun_dirs):
        c = np.zeros((len(sun_dirs), 25))
        c[:, 0] = self.value * math.sqrt(4 * math.pi)
        return c

    def reward(self, sun_dirs, view_dirs):
        self.calls += 1
        return np.clip(np.sum(real_sh_basis(view_dirs, 4) * self.coefficients(sun_dirs), -1), 0, 1)


def test_synthetic_model_satisfies_interface():
    m = E.SyntheticRewardMap()
    assert isinstance(m, E.RewardMap) and isinstance(ConstantField(0.3), E.RewardMap)
    rng = np.random.default_rng(0)
    s, v = unit(rng.normal(size=(500, 3))), unit(rng.normal(size=(500, 3)))
    r = m.reward(s, v)
    assert r.shape == (500,) and r.min() >= 0 and r.max() <= 1 and r.std() > 0.05
    assert m.coefficients(s).shape == (500, 25)
    # reward() (addition theorem) is the eq. (6) SH dot product.
    np.testing.assert_allclose(r, np.clip(np.sum(real_sh_basis(v, 4) * m.coefficients(s), -1), 0, 1), atol=1e-12)
    with pytest.raises(ValueError, match="view_dirs"):
        m.reward(s, v[:, :2])
    with pytest.raises(ValueError, match="rows"):
        m.reward(s, v[:10])


def test_synthetic_coefficients_are_the_sh_projection_of_the_documented_field():
    m = E.SyntheticRewardMap(withheld_dir=(0.3, -0.2, 1.0), lobe_weight=0.7, lobe_sharpness=4.0, backlit_weight=0.5)
    dirs, w = sphere_quadrature()
    y = real_sh_basis(dirs, 4)
    wd = unit([0.3, -0.2, 1.0])
    for nu in (0.0, 1.0, 2.5):
        s = sun_direction_body(nu, 0.0, 0.0)
        f = 0.7 * np.exp(4.0 * (dirs @ wd - 1.0)) + 0.5 * ((1.0 - dirs @ s) / 2.0) ** 2
        projected = (y * (w * f)[:, None]).sum(0)
        np.testing.assert_allclose(m.coefficients(s[None])[0], projected, atol=1e-10)


def test_synthetic_field_depends_on_the_sun_and_peaks_where_documented():
    m = E.SyntheticRewardMap()
    v = np.array([[1.0, 0.0, 0.0]])
    lit = m.reward(np.array([[1.0, 0.0, 0.0]]), v)[0]  # Sun behind the camera
    back = m.reward(np.array([[-1.0, 0.0, 0.0]]), v)[0]  # chaser on the anti-Sun side
    assert back > lit + 0.3
    wing = m.reward(np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]))[0]
    assert wing > lit + 0.3  # the withheld +z lobe
    with pytest.raises(ValueError, match="withheld_dir"):
        E.SyntheticRewardMap(withheld_dir=(0, 0, 0))
    with pytest.raises(ValueError, match="lobe_sharpness"):
        E.SyntheticRewardMap(lobe_sharpness=-1.0)


def test_image_reward_eq14_queries_the_model_only_for_successful_captures():
    m = ConstantField(0.4)
    req = np.array([True, True, True, False, True])
    valid = np.array([True, False, True, True, True])
    novel = np.array([True, True, False, True, True])
    dirs = unit(np.ones((5, 3)))
    r = E.image_reward(m, req, valid, novel, dirs, dirs)
    np.testing.assert_allclose(r, [0.4, 0, 0, 0, 0.4])
    assert m.calls == 1
    assert not E.image_reward(m, np.zeros(5, bool), valid, novel, dirs, dirs).any() and m.calls == 1


def test_env_uses_a_passed_reward_map():
    m = ConstantField(0.3)
    env = E.SplatRLInspectionEnv(reward_map=m)
    obs, _ = env.reset(options={"state": [0.0, 50.0, 0.0, 0.0, 0.0, 0.0], "true_anomaly": 0.2})
    assert obs[14] == pytest.approx(0.3, rel=1e-6) and not obs[15:].any()
    _, reward, _, _, info = env.step(np.array([0, 0, 0, -1, 1], np.float32))
    assert reward == pytest.approx(0.3) and info["capture"]["reward"] == pytest.approx(0.3)
    _, reward, _, _, info = env.step(np.array([0, 0, 0, -1, 1], np.float32))  # same view: not novel
    assert reward == 0.0 and m.calls == 1


def test_env_rejects_bad_reward_maps():
    class WrongShape(ConstantField):
        def coefficients(self, sun_dirs):
            return np.zeros((len(sun_dirs), 16))

    class OutOfRange(ConstantField):
        def reward(self, sun_dirs, view_dirs):
            return np.array([1.5])

    with pytest.raises(ValueError, match="25"):
        E.SplatRLInspectionEnv(reward_map=WrongShape(0.1))
    env = E.SplatRLInspectionEnv(reward_map=OutOfRange(0.1))
    env.reset(options={"state": [0.0, 50.0, 0.0, 0.0, 0.0, 0.0], "true_anomaly": 0.2})
    with pytest.raises(ValueError, match="outside"):
        env.step(np.array([0, 0, 0, -1, 1], np.float32))
