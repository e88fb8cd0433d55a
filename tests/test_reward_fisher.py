"""FisherRF's information gain (splatrl.reward.fisher): the C Fisher backward against torch autograd
pixel by pixel, the EIG grid's table and reward, and the greedy selection."""

import numpy as np
import pandas as pd
import pytest
import torch

from splatrl.gs.model import GaussianModel
from splatrl.render.camera import look_at
from splatrl.reward.fisher import (FISHER_COLUMNS, ViewFisher, compute_fisher_grid, eig, eig_reward,
                                   fisher_diagonal, fisher_greedy_views, selected_mask)


def _small_model(n=6, seed=0, appearance="sun", backend="cpu"):
    """A handful of Gaussians in front of the camera, every parameter group away from its start."""
    rng = np.random.default_rng(seed)
    m = GaussianModel.from_points(rng.normal(size=(n, 3)) * 0.3, rng.uniform(0.2, 0.9, (n, 3)),
                                  normals=rng.normal(size=(n, 3)), scales=np.full(n, 0.25), opacity=0.6,
                                  appearance=appearance, sh_degree=2, sun_vis_degree=1, backend=backend)  # fmt: skip
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        m.log_scales.add_(torch.randn(m.log_scales.shape, generator=g) * 0.3)
        q = torch.randn(m.quats.shape, generator=g)
        m.quats.copy_(q / q.norm(dim=1, keepdim=True))
        m.opacity_logits.normal_(0.5, 1.0, generator=g)
        m.sh_rest.normal_(0, 0.15, generator=g)
        if appearance == "sun":
            m.sun_vis.normal_(0, 1.0, generator=g)
            m.specular_logits.normal_(-1.0, 1.0, generator=g)
    return m


def _reference_fisher(model, viewmat, K, w, h, sun):
    """Σ over pixels and channels of (∂C_p,ch/∂θ)² by torch autograd, one output at a time, on the
    torch backend (PyTorch projection, compositing and colours)."""
    ref = GaussianModel({k: v.detach() for k, v in model.named_parameters()}, model.appearance, model.sh_degree,
                        model.sun_vis_degree, model.specular_exponent, backend="torch")  # fmt: skip
    rgb = ref.render(viewmat, K, w, h, sun, depth=False)["rgb"]
    params = dict(ref.named_parameters())
    H = {k: torch.zeros_like(p, dtype=torch.float64) for k, p in params.items()}
    for y in range(h):
        for x in range(w):
            for ch in range(3):
                grads = torch.autograd.grad(rgb[y, x, ch], list(params.values()), retain_graph=True, allow_unused=True)
                for k, g in zip(params, grads):
                    if g is not None:
                        H[k] += g.double() ** 2
    return H, rgb.detach()


@pytest.mark.parametrize("appearance", ["sun", "sh"])
def test_fisher_diagonal_matches_autograd_pixel_by_pixel(appearance):
    m = _small_model(appearance=appearance)
    w, h = 12, 10
    vm, K = look_at(np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), 3.0, 0.9, w, h)
    sun = np.array([0.6, 0.0, 0.8])
    ours = fisher_diagonal(m, vm, K, w, h, sun)
    ref, rgb = _reference_fisher(m, vm, K, w, h, sun)
    assert (rgb > 0).any()
    assert set(ours) == set(ref)
    for k in ref:
        scale = float(ref[k].abs().max()) + 1e-12
        torch.testing.assert_close(ours[k].double(), ref[k], rtol=2e-3, atol=2e-4 * scale, msg=k)
        if k != "sh_rest" or m.active_sh_degree > 0:
            assert float(ref[k].abs().max()) > 0, k  # every group is exercised


def test_fisher_of_an_eclipse_view_is_zero_and_of_a_lit_one_not():
    m = _small_model()
    vm, K = look_at(np.array([0.0, 0.0, 1.0]), 3.0, 0.9, 16, 16)
    dark = fisher_diagonal(m, vm, K, 16, 16, np.zeros(3))
    lit = fisher_diagonal(m, vm, K, 16, 16, np.array([0.0, 0.0, 1.0]))
    assert all(float(v.abs().max()) == 0 for v in dark.values())
    assert float(lit["means"].sum()) > 0 and float(lit["albedo_logits"].sum()) > 0


@pytest.mark.parametrize("deg", [0, 2])
def test_sun_colour_fisher_terms_are_autograds(deg):
    """The C pass (GaussianModel.sun_colors_fisher) gives the channel sums of the squared gradients
    of three autograd backward passes and their means' gradients bit for bit."""
    from splatrl.gs.model import SUN_COLOR_PARAMS

    m = _small_model(n=40, seed=2)
    m.active_sh_degree = deg
    center, sun = torch.tensor([0.4, -1.2, 2.5]), m.sun_tensor(np.array([0.6, 0.3, 0.75]))
    col, sq, jm = m.sun_colors_fisher(center, sun)
    ref = m.colors(center, sun)
    assert torch.equal(col, ref.detach())
    params = [getattr(m, n) for n in SUN_COLOR_PARAMS]
    jac = torch.zeros(3, m.num_gaussians, sq.shape[1])
    for ch in range(3):
        grads = torch.autograd.grad(ref[:, ch].sum(), params, retain_graph=True, allow_unused=True)
        jac[ch] = torch.cat([(torch.zeros_like(p) if g is None else g).reshape(m.num_gaussians, -1)
                             for g, p in zip(grads, params)], 1)  # fmt: skip
    assert torch.equal(jm, jac[:, :, :3].transpose(0, 1))
    torch.testing.assert_close(sq, (jac * jac).sum(0), rtol=1e-6, atol=0)
    rest = sq[:, -m.sh_rest[0].numel():]
    assert float(rest.abs().max()) == 0 if deg == 0 else bool((sq.amax(0) > 0).all())  # every column exercised
    dark = m.sun_colors_fisher(center, torch.zeros(3))
    assert all(float(t.abs().max()) == 0 for t in dark)


@pytest.mark.parametrize("appearance", ["sun", "sh"])
def test_fast_eig_is_the_full_diagonals(appearance):
    """ViewFisher.eig (the grid's path, no [N, P] diagonal) equals eig() of the full diagonal, with
    and without excluded columns (the means' too: their cross term), against an H_train of one view
    with some Gaussians unseen (weight 1/λ)."""
    m = _small_model(n=30, seed=3, appearance=appearance)
    vf = ViewFisher(m)
    w, h = 16, 12
    cams = [vf.camera(*look_at(d / np.linalg.norm(d), 3.0, 0.9, w, h), w, h)
            for d in (np.array([0.3, -0.5, 0.8]), np.array([-0.7, 0.2, 0.4]), np.array([0.1, 0.9, -0.3]))]
    suns = [np.array([0.6, 0.0, 0.8]), np.array([-0.3, 0.9, 0.2])]
    H_train = vf.diagonal(cams[2], suns[1])
    H_train[::4] = 0.0  # Gaussians never seen in training
    for exclude in ([], ["quats", "sh_rest"], ["means", "opacity_logits"]):
        keep = selected_mask(vf, exclude) if exclude else None
        for lam in (1e-6, 1e-2):
            W = vf.eig_weights(H_train, lam, keep)
            for cam in cams[:2]:
                wcam = vf.weighted_camera(cam, W)
                for s in suns:
                    full = eig(vf.diagonal(cam, s), H_train, lam, keep)
                    assert full > 0
                    assert vf.eig(wcam, s) == pytest.approx(full, rel=1e-4), (exclude, lam)


def test_fisher_forward_is_the_colours_forward_and_the_packed_m_the_full():
    """The per-view forward (fisher_forward: T and stopping positions of one channel of zeros) is
    bit for bit that of the colours of any Sun direction, so composite_fisher gives the same sums
    with it as with its own; fisher_full unpacks the upper triangle into the symmetric M."""
    from splatrl.gs import raster

    m = _small_model(n=30, seed=4)
    vf = ViewFisher(m)
    w, h = 20, 14
    cam = vf.camera(*look_at(np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), 3.0, 0.9, w, h), w, h)
    T, last = cam["forward"]
    for sun in (np.array([0.6, 0.0, 0.8]), np.array([-0.3, 0.9, 0.2])):
        col = vf.colour_terms(cam["center"], m.sun_tensor(sun))[0]
        p = cam["proj"]
        img, T_col, last_col = torch.empty(h, w, 3), torch.empty(h, w), torch.empty(h, w, dtype=torch.int32)
        assert raster.native.lib().gs_forward(m.num_gaussians, 3, p["means2d"].data_ptr(), p["radii"].data_ptr(),
                                              p["conics"].data_ptr(), vf.opacities.data_ptr(), col.data_ptr(),
                                              p["offsets"].data_ptr(), p["ids"].data_ptr(), w, h, img.data_ptr(),
                                              T_col.data_ptr(), last_col.data_ptr(), 1) == 0  # fmt: skip
        assert float(img.max()) > 0 and float(T.min()) < 1
        assert torch.equal(T_col, T) and torch.equal(last_col, last)
        shared = raster.composite_fisher(p, vf.opacities, col, w, h, forward=cam["forward"])
        own = raster.composite_fisher(p, vf.opacities, col, w, h, forward=(T_col, last_col))
        assert all(torch.equal(own[k], shared[k]) for k in ("M21", "X", "S"))
    M = raster.fisher_full(shared["M21"])
    iu = raster.FISHER_TRIU
    assert torch.equal(M, M.transpose(1, 2)) and torch.equal(M[:, iu[0], iu[1]], shared["M21"])
    assert float(M.abs().max()) > 0


def test_eig_reward_maps_log_eig_like_eq10():
    e = np.array([1.0, 10.0, 100.0, np.nan, 1000.0])
    r = eig_reward(e, 0.0, 1.0)
    np.testing.assert_allclose(r, [0.0, 1 / 3, 2 / 3, 0.0, 1.0])
    assert eig_reward(np.array([5.0, 5.0]), 0.0, 1.0).tolist() == [1.0, 1.0]
    with pytest.raises(ValueError, match="quantiles"):
        eig_reward(e, 0.6, 0.5)


def test_fisher_grid_table_and_greedy():
    from synthetic_gs import teacher_views

    train = teacher_views(n_views=4, size=16, n_gaussians=20, seed=1)
    m = _small_model(n=20, seed=1)
    dirs = np.array([[0, 0, 1.0], [0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]])
    contexts = [{"index": 0, "true_anomaly": 0.0, "sun_dir": [0.0, 0.6, 0.8], "eclipse": False},
                {"index": 1, "true_anomaly": 3.1, "sun_dir": [-1.0, 0.0, 0.0], "eclipse": True}]

    def camera(v):
        return look_at(np.asarray(v, float), 3.0, 0.9, 16, 16)

    table, info = compute_fisher_grid(m, train, contexts, dirs, camera, 16, 16, 1e-6, [], 0.0, 1.0, keep_views=True)
    assert list(table.columns) == FISHER_COLUMNS and len(table) == 8
    lit = ~table["eclipse"]
    assert table.loc[~lit, "reward"].eq(0).all() and table.loc[~lit, "eig"].isna().all()
    assert (table.loc[lit, "eig"] > 0).all() and table.loc[lit, "reward"].between(0, 1).all()
    # two identical candidate views: the same gain; after taking one the other's drops
    e = table.set_index(["context", "view"])["eig"]
    assert e[(0, 0)] == pytest.approx(e[(0, 1)], rel=1e-6)
    for v in range(4):  # the grid's EIG (ViewFisher.eig) is eig() of the pair's full diagonal
        assert e[(0, v)] == pytest.approx(eig(info["H_pairs"][(0, v)], info["H_train"], 1e-6), rel=1e-4)
    H0 = info["H_pairs"][(0, 0)]
    after = eig(info["H_pairs"][(0, 1)], info["H_train"] + H0, 1e-6)
    assert after < 0.5 * e[(0, 1)]
    # the greedy with the novelty rule off: picks one of the twins, then not the other at once
    fisher_of = lambda c, v: info["H_pairs"][(c, v)]  # noqa: E731
    chosen = fisher_greedy_views(table, 3, 0.0, info["H_train"], fisher_of, 1e-6)
    assert list(chosen.columns)[:10] == ["true_anomaly", "view_x", "view_y", "view_z", "sun_x", "sun_y", "sun_z",
                                         "context", "view", "reward_seen"]  # fmt: skip
    assert chosen["context"].eq(0).all() and chosen["view"].nunique() == 3
    # the lazy greedy picks what the plain greedy (every candidate re-scored each step) picks
    H, remaining, plain = info["H_train"].clone(), [0, 1, 2, 3], []
    for _ in range(3):
        scores = [eig(info["H_pairs"][(0, v)], H, 1e-6) for v in remaining]
        best = remaining[int(np.argmax(scores))]
        plain.append(best)
        H += info["H_pairs"][(0, best)]
        remaining.remove(best)
    assert chosen["view"].tolist() == plain
    np.testing.assert_allclose(chosen["eig_gain"].iloc[0], e.loc[0].max(), rtol=1e-6)
    # with the novelty rule the twin is never taken; too few novel views raise
    novel = fisher_greedy_views(table, 3, 10.0, info["H_train"], fisher_of, 1e-6)
    assert sorted(novel["view"].tolist()) in ([0, 2, 3], [1, 2, 3])
    with pytest.raises(RuntimeError, match="only 3 of 4"):
        fisher_greedy_views(table, 4, 10.0, info["H_train"], fisher_of, 1e-6)


def test_fisher_grid_reads_as_a_reward_model_field(tmp_path):
    """The table is read as the reward model reads the geometric grid (lattice columns, reward)."""
    from splatrl.reward.evaluate import load_psnr_grid
    from splatrl.reward.fisher import FISHER_GRID_FILE

    rows = [(c, 0.1 * c, False, 1.0, 0.0, 0.0, v, 0.0, 0.0, 1.0, 1.0 + v, 0.0, 0.5) for c in range(2) for v in range(3)]
    pd.DataFrame(rows, columns=FISHER_COLUMNS).to_csv(tmp_path / FISHER_GRID_FILE, index=False)
    table = load_psnr_grid(tmp_path, FISHER_GRID_FILE, FISHER_COLUMNS)
    assert len(table) == 6 and table["reward"].eq(0.5).all()


def test_view_fisher_needs_the_c_backend():
    with pytest.raises(ValueError, match="C backend"):
        ViewFisher(_small_model(backend="torch"))
