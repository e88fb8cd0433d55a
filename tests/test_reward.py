"""Reward model: PSNR and eq. (10), the PSNR grid loop, the Sun-conditioned SH MLP, baselines, configs."""

import numpy as np
import pytest
import torch

from splatrl.config import ConfigError
from splatrl.orbit import in_eclipse, sun_direction_body
from splatrl.render.camera import fibonacci_sphere
from splatrl.reward.baselines import InterpolatedSH, StaticSH, fit_sh_coefficients
from splatrl.reward.config import PSNRGridConfig, RewardModelConfig
from splatrl.reward.model import SunSHRewardMap, build_coefficient_mlp, eclipse_sun_x, fit_sun_sh_reward_map
from splatrl.reward.psnr import GRID_COLUMNS, compute_psnr_grid, psnr, psnr_reward
from splatrl.core.sh import real_sh_basis
from splatrl.reward.evaluate import regression_scores

# ---------------------------------------------------------------- eqs. (9) and (10)


def test_psnr_eq9():
    gt = np.zeros((4, 5, 3))
    assert psnr(gt + 0.1, gt) == pytest.approx(20.0)  # MSE 1e-2
    assert psnr(gt + 0.01, gt) == pytest.approx(40.0)
    assert psnr(gt, gt) == pytest.approx(100.0)  # MSE floor: finite for identical images
    with pytest.raises(ValueError, match="shapes differ"):
        psnr(gt, gt[:, :4])


@pytest.mark.parametrize(
    "p,expected", [(20.0, 1.0), (35.0, 0.0), (27.5, 0.5), (10.0, 1.0), (50.0, 0.0), (32.0, 0.2), (100.0, 0.0)]
)
def test_psnr_reward_eq10_edges(p, expected):
    assert psnr_reward(p, 20.0, 35.0) == pytest.approx(expected)  # the paper's bounds


def test_psnr_reward_bounds_and_arrays():
    np.testing.assert_allclose(psnr_reward(np.array([20.0, 25.0, 30.0]), 20.0, 30.0), [1.0, 0.5, 0.0])
    assert np.isnan(psnr_reward(np.array([np.nan]), 20.0, 35.0)[0])
    with pytest.raises(ValueError, match="must exceed"):
        psnr_reward(25.0, 30.0, 30.0)


# ---------------------------------------------------------------- the grid loop


def _contexts(n: int = 8):
    nu = 2 * np.pi * np.arange(n) / n
    s, e = sun_direction_body(nu, 0.0, 0.0), in_eclipse(nu, 400e3, 0.0, 0.0)
    return [{"index": i, "true_anomaly": float(nu[i]), "sun_dir": s[i].tolist(), "eclipse": bool(e[i])} for i in range(n)]


def test_psnr_grid_loop_scores_known_errors_and_skips_eclipse():
    calls = []
    w, h = 6, 4

    def render_gt(viewmat, K, width, height, sun_dir):
        calls.append(np.asarray(sun_dir))
        img = np.zeros((height, width, 3))
        img[...] = 0.5 + 0.3 * np.asarray(sun_dir)[0]
        return img

    def render_pred(viewmat, K, width, height, sun_dir):
        # A uniform error 0.05 (1.5 + v_z) per view: PSNR known in closed form. Torch output, as a
        # GS model gives.
        z = viewmat[0, 3]
        return torch.as_tensor(render_gt(viewmat, K, width, height, sun_dir) + 0.05 * (1.5 + z))

    def camera(v):
        vm = np.eye(4)
        vm[0, 3] = v[2]  # the fake renderers only need the view's z, carried in the translation
        return vm, np.eye(3)

    ctx = _contexts(8)
    views = fibonacci_sphere(5)
    table, timing = compute_psnr_grid(render_pred, render_gt, camera, ctx, views, w, h, 20.0, 35.0, measure="image")
    assert list(table.columns) == GRID_COLUMNS and len(table) == 8 * 5
    lit = ~table["eclipse"]
    n_lit_ctx = sum(not c["eclipse"] for c in ctx)
    assert 0 < n_lit_ctx < 8 and timing["n_rendered"] == 5 * n_lit_ctx
    assert len(calls) == 2 * 5 * n_lit_ctx  # render_gt is also used inside render_pred
    expected = -10 * np.log10((0.05 * (1.5 + table.loc[lit, "view_z"])) ** 2)
    np.testing.assert_allclose(table.loc[lit, "psnr"], expected, rtol=1e-9)
    np.testing.assert_allclose(table.loc[lit, "reward"], psnr_reward(expected, 20.0, 35.0))
    assert table.loc[~lit, "psnr"].isna().all() and (table.loc[~lit, "reward"] == 0).all()


def test_psnr_grid_loop_rejects_bad_input():
    def r(*a):
        return np.zeros((4, 4, 3))

    def grid(ctx, views, w, h):
        return compute_psnr_grid(r, r, lambda v: (np.eye(4), np.eye(3)), ctx, views, w, h, 20.0, 35.0, measure="image")

    with pytest.raises(ValueError, match=r"\[V,3\]"):
        grid(_contexts(2), np.zeros((3, 2)), 4, 4)
    with pytest.raises(ValueError, match="lacks key"):
        grid([{"index": 0}], fibonacci_sphere(2), 4, 4)
    with pytest.raises(ValueError, match=r"\[H,W,3\]"):
        grid(_contexts(2)[:1], fibonacci_sphere(2), 5, 4)


# ---------------------------------------------------------------- the Sun-conditioned model


def _sun_field(s, v):
    """A Sun-dependent reward field inside [0, 1], smooth in s and of SH degree 2 in v."""
    return 0.45 + 0.3 * np.sum(s * v, -1) + 0.15 * (v[..., 2] ** 2 - 1 / 3) - 0.1 * s[..., 1] * v[..., 0]


def _synthetic_grid(n_ctx: int = 24, n_views: int = 120):
    nu = 2 * np.pi * np.arange(n_ctx) / n_ctx
    suns = sun_direction_body(nu, 0.0, 0.0)
    views = fibonacci_sphere(n_views)
    s = np.repeat(suns, n_views, 0)
    v = np.tile(views, (n_ctx, 1))
    return s, v, _sun_field(s, v), np.repeat(np.arange(n_ctx), n_views)


def test_model_reproduces_sun_dependent_field():
    s, v, r, ctx = _synthetic_grid()
    val = np.isin(ctx, [0, 6, 12, 18])
    cfg = RewardModelConfig.default(epochs=1500)
    model, info = fit_sun_sh_reward_map(s[~val], v[~val], r[~val], cfg, seed=3, val=(s[val], v[val], r[val]))
    train_score = regression_scores(model.reward(s[~val], v[~val]), r[~val])
    val_score = regression_scores(model.reward(s[val], v[val]), r[val])
    assert train_score["r2"] > 0.995, train_score
    assert val_score["r2"] > 0.98, val_score
    assert info["history"][-1]["epoch"] == 1500
    assert info["history"][-1]["val_mse"] == pytest.approx(val_score["mse"], rel=1e-3)
    # The field really depends on the Sun: one static SH fit cannot follow it.
    static = StaticSH.fit(s[~val], v[~val], r[~val], 4)
    assert regression_scores(static.reward(s[val], v[val]), r[val])["r2"] < 0.5


def test_numpy_forward_matches_torch_and_save_load(tmp_path):
    with torch.random.fork_rng():
        torch.manual_seed(0)
        mlp = build_coefficient_mlp(4, 16, 2).double()
    model = SunSHRewardMap.from_torch(mlp, 4, eclipse_gate=eclipse_sun_x(400e3))
    rng = np.random.default_rng(0)
    s = rng.normal(size=(9, 3))
    s[:, 0] = np.abs(s[:, 0])  # all lit
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    np.testing.assert_allclose(model.coefficients(s), mlp(torch.as_tensor(s)).detach().numpy(), atol=1e-12)
    v = rng.normal(size=(9, 3))
    r = model.reward(s, v)
    assert r.shape == (9,) and np.all((r >= 0) & (r <= 1))
    assert model.reward(s[0], v[0]).shape == ()  # single query
    model.save(tmp_path / "m.npz")
    loaded = SunSHRewardMap.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(loaded.reward(s, v), r)
    assert loaded.eclipse_gate == model.eclipse_gate
    np.save(tmp_path / "other.npy", np.zeros(3))
    with pytest.raises(ValueError):
        SunSHRewardMap.load(tmp_path / "other.npy")


def test_eclipse_gate_matches_orbit_shadow_and_zeroes_reward():
    nu = np.linspace(0, 2 * np.pi, 3601)
    for alt, beta in ((400e3, 0.0), (400e3, 0.3), (2000e3, 0.0)):
        s = sun_direction_body(nu, 0.0, beta)
        np.testing.assert_array_equal(s[:, 0] < eclipse_sun_x(alt), in_eclipse(nu, alt, 0.0, beta))
    s, v, r, ctx = _synthetic_grid(12, 40)
    dark = in_eclipse(np.repeat(2 * np.pi * np.arange(12) / 12, 40), 400e3, 0.0, 0.0)
    r = np.where(dark, 0.0, r)
    model, _ = fit_sun_sh_reward_map(s, v, r, RewardModelConfig.default(epochs=50), eclipse_gate=eclipse_sun_x(400e3))
    assert np.all(model.coefficients(s[dark]) == 0) and np.all(model.reward(s[dark], v[dark]) == 0)
    assert np.any(model.coefficients(s[~dark]) != 0)
    with pytest.raises(ValueError, match="eclipse"):
        fit_sun_sh_reward_map(s[dark], v[dark], r[dark], RewardModelConfig.default(epochs=5),
                              eclipse_gate=eclipse_sun_x(400e3))


def test_fit_rejects_bad_samples():
    s, v, r, _ = _synthetic_grid(4, 10)
    with pytest.raises(ValueError, match="counts differ"):
        fit_sun_sh_reward_map(s, v[:-1], r, RewardModelConfig.default(epochs=1))
    with pytest.raises(ValueError, match="non-finite"):
        fit_sun_sh_reward_map(s, v, np.full_like(r, np.nan), RewardModelConfig.default(epochs=1))
    with pytest.raises(ValueError, match="zero-length"):
        fit_sun_sh_reward_map(np.zeros_like(s), v, r, RewardModelConfig.default(epochs=1))


# ---------------------------------------------------------------- baselines


def test_sh_least_squares_recovers_coefficients():
    v = fibonacci_sphere(200)
    c = np.random.default_rng(1).normal(size=25)
    np.testing.assert_allclose(fit_sh_coefficients(v, real_sh_basis(v, 4) @ c, 4), c, atol=1e-6)


def test_interpolated_sh_nearest_and_linear():
    suns = sun_direction_body(np.radians([0.0, 90.0]), 0.0, 0.0)
    coeffs = np.zeros((2, 4))
    coeffs[0, 0], coeffs[1, 0] = 1.0, 3.0
    lin = InterpolatedSH(suns, coeffs, 1, "linear")
    near = InterpolatedSH(suns, coeffs, 1, "nearest")
    np.testing.assert_allclose(lin.coefficients(suns)[:, 0], [1.0, 3.0])  # exact at the contexts
    q = sun_direction_body(np.radians([30.0, 45.0]), 0.0, 0.0)
    np.testing.assert_allclose(lin.coefficients(q)[:, 0], [1 + 2 * 30 / 90, 2.0])  # linear in angle
    np.testing.assert_allclose(near.coefficients(q[:1])[:, 0], [1.0])
    with pytest.raises(ValueError, match="mode"):
        InterpolatedSH(suns, coeffs, 1, "cubic")


# ---------------------------------------------------------------- configs


def test_configs_hold_the_paper_values_and_reject_bad_keys():
    g, m = PSNRGridConfig.default(), RewardModelConfig.default()  # config/config.yaml's
    assert (g.n_views, g.psnr_low_db, g.psnr_high_db) == (200, 20.0, 35.0)
    assert (m.degree, m.hidden, m.layers, m.lr, m.weight_decay, m.epochs) == (4, 64, 3, 3e-3, 1e-5, 5000)
    assert m.val_contexts == [0, 6, 12, 18]
    with pytest.raises(ConfigError, match="reward_model.epoch"):
        RewardModelConfig.from_dict({"epoch": 10})
    with pytest.raises(ConfigError, match="psnr_high_db"):
        PSNRGridConfig.default(psnr_low_db=35, psnr_high_db=20)
    for bad in ({"degree": -1}, {"lr": 0}, {"val_contexts": [1, 1]}, {"hidden": 2.5}, {"eclipse_gate": "yes"}):
        with pytest.raises(ConfigError, match="reward_model"):
            RewardModelConfig.default(**bad)
    with pytest.raises(ConfigError, match="n_views"):
        PSNRGridConfig.default(n_views=0)
