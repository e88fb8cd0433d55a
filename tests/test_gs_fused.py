"""The fused C kernels of training (appearance, loss, depth order) against their torch references."""

import numpy as np
import pytest
import torch

from splatrl.gs.config import GSConfig
from splatrl.gs.model import PARAM_NAMES, GaussianModel
from splatrl.gs.raster import depth_order
from splatrl.gs.train import initial_model, make_optimizer, photometric_loss, photometric_loss_reference
from synthetic_gs import teacher_views


def _model(n=200, seed=0, sun_vis_degree=2):
    """A "sun" model with every parameter group away from its initial value."""
    rng = np.random.default_rng(seed)
    m = GaussianModel.from_points(rng.normal(size=(n, 3)) * 0.4, rng.random((n, 3)), normals=rng.normal(size=(n, 3)),
                                  sh_degree=3, sun_vis_degree=sun_vis_degree, backend="cpu")
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        m.sh_rest.normal_(0, 0.2, generator=g)
        m.sun_vis.normal_(0, 1.0, generator=g)
        m.specular_logits.normal_(0, 2.0, generator=g)
        m.albedo_logits.normal_(0, 1.0, generator=g)
    return m


@pytest.mark.parametrize("deg", [0, 1, 2, 3])
@pytest.mark.parametrize("sun_vis_degree", [0, 2, 4])
def test_fused_sun_colors_match_the_torch_reference(deg, sun_vis_degree):
    m = _model(sun_vis_degree=sun_vis_degree)
    m.active_sh_degree = deg
    cam = torch.tensor([0.5, -3.0, 2.0])
    sun = torch.tensor([0.3, 0.8, -0.52])
    sun = sun / sun.norm()
    upstream = torch.randn(m.num_gaussians, 3, generator=torch.Generator().manual_seed(1))
    results = []
    for fn in (m.colors, m.colors_reference):
        m.zero_grad(set_to_none=True)
        c = fn(cam, sun)
        (c * upstream).sum().backward()
        results.append((c.detach(), {k: p.grad.clone() for k, p in m.named_parameters() if p.grad is not None}))
    (ca, ga), (cb, gb) = results
    torch.testing.assert_close(ca, cb, rtol=1e-5, atol=1e-6)
    assert (cb == 0).any() and (cb > 0).any()  # both sides of the final max(0, .)
    # at degree 0 sh_rest gets no gradient at all (not zeros), which Adam treats differently
    expect = set(PARAM_NAMES["sun"]) - {"log_scales", "quats", "opacity_logits"} - ({"sh_rest"} if deg == 0 else set())
    assert set(ga) == set(gb) == expect
    for k in expect:
        torch.testing.assert_close(ga[k], gb[k], rtol=1e-4, atol=1e-6, msg=k)


@pytest.mark.parametrize("deg", [1, 3])
def test_fused_sun_colors_of_each_gaussian_do_not_depend_on_its_neighbours(deg):
    """The kernel runs 8 Gaussians at a time (one per vector lane; a partial block at the end):
    each Gaussian's colour and gradients are the same bits alone, at any lane and in any block."""
    m = _model(n=37, sun_vis_degree=4)  # 4 blocks and a partial one; 25 visibility coefficients
    m.active_sh_degree = deg
    cam, sun = torch.tensor([0.5, -3.0, 2.0]), torch.tensor([0.6, 0.0, 0.8])
    upstream = torch.randn(m.num_gaussians, 3, generator=torch.Generator().manual_seed(2))

    def run(idx):
        sub = GaussianModel({k: p.detach()[idx].clone() for k, p in m.named_parameters()}, sh_degree=3,
                            sun_vis_degree=4, backend="cpu")
        sub.active_sh_degree = deg
        c = sub.colors(cam, sun)
        (c * upstream[idx]).sum().backward()
        return c.detach(), {k: p.grad for k, p in sub.named_parameters() if p.grad is not None}

    c_all, g_all = run(torch.arange(37))
    for idx in (torch.tensor([5]), torch.arange(3, 14), torch.arange(36, -1, -1)):  # alone, shifted, reversed
        c, g = run(idx)
        assert torch.equal(c, c_all[idx])
        for k in g_all:
            assert torch.equal(g[k], g_all[k][idx]), k


def test_fused_colors_are_black_in_eclipse():
    m = _model()
    c = m.colors(torch.tensor([0.0, 0.0, 5.0]), torch.zeros(3))
    assert c.shape == (m.num_gaussians, 3) and c.abs().max() == 0


@pytest.mark.parametrize("shape", [(128, 128), (37, 45)])
def test_fused_photometric_loss_matches_the_torch_reference(shape):
    g = torch.Generator().manual_seed(0)
    target = torch.rand(*shape, 3, generator=g)
    pred = (target + 0.2 * torch.randn(*shape, 3, generator=g)).clamp(0, 1).requires_grad_()
    out = []
    for fn in (photometric_loss, photometric_loss_reference):
        pred.grad = None
        loss, l1 = fn(pred, target, 0.2)
        (loss + 0.5 * l1).backward()
        out.append((loss.detach(), l1.detach(), pred.grad.clone()))
    (la, l1a, ga), (lb, l1b, gb) = out
    torch.testing.assert_close(la, lb, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(l1a, l1b, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(ga, gb, rtol=1e-4, atol=1e-8)


def test_depth_order_is_the_stable_argsort_of_the_rendered():
    g = torch.Generator().manual_seed(0)
    depths = torch.randint(1, 30, (5000,), generator=g).float() * 0.25  # many ties
    radii = torch.rand(5000, 2, generator=g) * 3
    radii[::7, 0] = 0
    radii[::11, 1] = 0
    visible = torch.nonzero((radii > 0).all(-1)).squeeze(1)
    ref = visible[torch.argsort(depths[visible], stable=True)]
    assert torch.equal(depth_order(radii, depths), ref)
    assert depth_order(torch.zeros(4, 2), torch.ones(4)).numel() == 0


def test_training_steps_match_the_torch_reference_path():
    """A few training steps (fixed seed, SH degree rising 0..3) with the fused appearance and loss:
    at each step the torch reference path, given the same parameters, renders the same image and
    gives the same gradient for every parameter group. (The reference is re-synchronised each
    step: Adam turns rounding-level gradients, e.g. of the quaternions of isotropic Gaussians, into
    lr-sized steps, so two free-running trainings part at float tolerance by construction.)"""
    views = teacher_views(n_views=6, size=48, n_gaussians=80, seed=0)
    cfg = GSConfig.default(**dict(init_points=400, backend="cpu"))
    (fast, extent), (ref, _) = (initial_model(views, cfg, np.random.default_rng(0)) for _ in range(2))
    ref.colors = ref.colors_reference
    opt = make_optimizer(fast, cfg, extent)
    for it in range(8):
        i = it % len(views)
        with torch.no_grad():
            for a, b in zip(fast.parameters(), ref.parameters()):
                b.copy_(a)
        grads, images = [], []
        for m, loss_fn in ((fast, photometric_loss), (ref, photometric_loss_reference)):
            m.active_sh_degree = min(it, 3)
            out = m.render(views.viewmats[i], views.Ks[i], views.width, views.height, views.sun_dirs[i])
            loss, _ = loss_fn(out["rgb"], torch.as_tensor(views.images[i]), cfg.ssim_lambda)
            loss.backward()
            images.append(out["rgb"].detach())
            grads.append({k: p.grad.clone() for k, p in m.named_parameters() if p.grad is not None})
        torch.testing.assert_close(images[0], images[1], rtol=1e-5, atol=1e-6)
        assert set(grads[0]) == set(grads[1]) == set(PARAM_NAMES["sun"]) - ({"sh_rest"} if it == 0 else set())
        for k in grads[1]:
            scale = grads[1][k].abs().max().item()
            torch.testing.assert_close(grads[0][k], grads[1][k], rtol=1e-4, atol=1e-5 * scale + 1e-8, msg=k)
        opt.step()
        opt.zero_grad(set_to_none=True)
        ref.zero_grad(set_to_none=True)


def test_init_perturb_ulp_moves_every_initial_mean_by_that_many_ulps():
    """The float-level perturbation of robustness studies: ±k ulps of every initial coordinate
    (nothing else), so two perturbations start from different bytes a rounding apart."""
    from splatrl.gs.train import perturb_ulp

    views = teacher_views(n_views=4, size=32, n_gaussians=40, seed=0)
    base, *_ = initial_model(views, GSConfig.default(**dict(init_points=200, backend="cpu")), np.random.default_rng(0))
    for k in (1, -1, 3):
        cfg = GSConfig.default(**dict(init_points=200, backend="cpu", init_perturb_ulp=k))
        model, _ = initial_model(views, cfg, np.random.default_rng(0))
        up = base.means.detach()
        for _ in range(abs(k)):
            up = torch.nextafter(up, torch.full_like(up, np.inf if k > 0 else -np.inf))
        assert torch.equal(model.means.detach(), up) and not torch.equal(model.means.detach(), base.means.detach())
        for name in ("log_scales", "opacity_logits"):
            assert torch.equal(getattr(model, name), getattr(base, name))
    x = torch.tensor([1.0, -2.0, 0.0])
    assert torch.equal(perturb_ulp(perturb_ulp(x, 2), -2), x)
