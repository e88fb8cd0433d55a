"""The forward-only renders of splatrl.gs.infer against GaussianModel.render: the same pixels,
alphas and depths bit for bit (torch.equal), with every term of the Sun-conditioned colour active."""

import numpy as np
import pytest
import torch
from synthetic_gs import teacher_views

from splatrl.gs import raster
from splatrl.gs.config import GSConfig
from splatrl.gs.infer import PASS_CHANNELS, Renderer
from splatrl.gs.model import GaussianModel
from splatrl.gs.native import lib as native_lib
from splatrl.gs.train import train
from splatrl.render.camera import fibonacci_sphere, look_at

SIZE = (40, 32)  # width, height: tiles cut at the right and bottom edges


def _busy_model(n=3000, seed=0, appearance="sun", sh_degree=3) -> GaussianModel:
    """Every parameter group random (view SH residual, Sun visibility, normals both ways, specular,
    opacities across the 1/255 cut), so each branch of the colour and the compositing is taken."""
    g = torch.Generator().manual_seed(seed)
    pts = torch.randn(n, 3, generator=g) * 0.4
    m = GaussianModel.from_points(pts.numpy(), torch.rand(n, 3, generator=g).numpy(), appearance=appearance,
                                  sh_degree=sh_degree, sun_vis_degree=2, scales=np.full(n, 0.05), backend="cpu")
    with torch.no_grad():
        for name, p in m.named_parameters():
            if name in ("sh_rest", "sun_vis", "albedo_logits", "specular_logits", "sh_dc"):
                p.copy_(torch.randn(p.shape, generator=g) * (0.3 if name == "sh_rest" else 1.5))
            elif name == "normals":
                p.copy_(torch.randn(p.shape, generator=g))
            elif name == "opacity_logits":
                p.copy_(torch.randn(p.shape, generator=g) * 3.0)
            elif name == "quats":
                p.copy_(torch.randn(p.shape, generator=g))
            elif name == "log_scales":
                p.add_(torch.randn(p.shape, generator=g) * 0.5)
    return m


def _suns(k=6, eclipse=False):
    az = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    s = np.stack([np.cos(az), np.sin(az), 0.3 * np.cos(3 * az)], 1) * 2.0  # not unit: normalised as render does
    return np.concatenate([s, np.zeros((1, 3))]) if eclipse else s


def _assert_renders_equal(model, views=4, suns=None, depth=True):
    W, H = SIZE
    r = Renderer(model)
    assert r.fast
    suns = _suns() if suns is None else suns
    for d in fibonacci_sphere(views):
        vm, K = look_at(d, 3.0, 1.0, W, H)
        out = r.render_suns(r.camera(vm, K, W, H), suns, depth=depth)
        assert out["rgb"].shape == (len(suns), H, W, 3)
        for j, s in enumerate(suns):
            with torch.no_grad():
                ref = model.render(vm, K, W, H, s, depth=depth)
            assert torch.equal(out["rgb"][j], ref["rgb"]), (d, j)
            assert torch.equal(out["alpha"], ref["alpha"])
            assert (out["depth"] is None) if not depth else torch.equal(out["depth"], ref["depth"])
        assert out["rgb"].abs().max() > 0.1  # the views see the model


@pytest.mark.parametrize("threads", [1, 2])
def test_renders_of_every_sun_at_once_equal_the_models_render_bit_for_bit(threads):
    """11 Sun directions (and one eclipse) in one call: 34 channels, three compositing passes."""
    model = _busy_model()
    with raster.render_threads(threads):
        _assert_renders_equal(model, suns=np.concatenate([_suns(11), np.zeros((1, 3))]))
    assert 3 * 12 + 1 > 2 * PASS_CHANNELS


@pytest.mark.parametrize("degree", [0, 1, 2])
def test_every_active_sh_degree(degree):
    model = _busy_model(n=800, seed=degree)
    model.active_sh_degree = degree
    _assert_renders_equal(model, views=2, depth=degree != 1)


def test_plain_sh_appearance():
    _assert_renders_equal(_busy_model(n=800, appearance="sh"), views=2, suns=_suns(3))


def test_a_trained_model():
    """A model after a short training (densified, pruned, parameters moved by Adam)."""
    views = teacher_views(n_views=8, size=40, n_gaussians=80, seed=0)
    cfg = GSConfig.default(iterations=40, init_points=600, densify_from=4, densify_interval=6, densify_until=30,
                           sh_degree_interval=5, log_interval=20, backend="cpu")
    model, _ = train(views, cfg, seed=1, progress=False)
    _assert_renders_equal(model, views=3, suns=views.sun_dirs[:5])


def test_single_render_and_eclipse_only():
    model = _busy_model(n=500)
    W, H = SIZE
    vm, K = look_at([0.3, -0.2, 0.9], 3.0, 1.0, W, H)
    r = Renderer(model)
    for s in ([1.0, 2.0, -0.5], np.zeros(3)):
        out = r.render(vm, K, W, H, s)
        with torch.no_grad():
            ref = model.render(vm, K, W, H, s)
        assert all(torch.equal(out[k], ref[k]) for k in ("rgb", "alpha", "depth"))


def test_composited_channels_equal_rasterize_in_chunks():
    """What the median depth composites: 30 per-Gaussian channels, in two passes of one projection,
    against rasterize's 15 at a time."""
    model = _busy_model(n=1500)
    W, H = SIZE
    chans = torch.rand(model.num_gaussians, 30, generator=torch.Generator().manual_seed(3))
    r = Renderer(model)
    for d in fibonacci_sphere(3):
        vm, K = look_at(d, 3.0, 1.0, W, H)
        out = r.composite(r.camera(vm, K, W, H), chans)
        with torch.no_grad():
            ref = [raster.rasterize(model.means, model.quats, model.scales, model.opacities, chans[:, c0:c0 + 15].contiguous(),
                                    torch.as_tensor(vm, dtype=torch.float32), K, W, H, backend="cpu") for c0 in (0, 15)]
        assert torch.equal(out["image"], torch.cat([o["rgb"] for o in ref], -1))
        assert torch.equal(out["alpha"], ref[1]["alpha"]) and torch.equal(out["depth"], ref[1]["depth"])


def test_the_reference_path_is_the_models_render(monkeypatch):
    """With fast_path off (or a backend other than the C library) every render is the model's own."""
    model = _busy_model(n=300)
    W, H = SIZE
    vm, K = look_at([0.0, 1.0, 0.0], 3.0, 1.0, W, H)
    monkeypatch.setattr(Renderer, "fast_path", False)
    r = Renderer(model)
    assert not r.fast
    out = r.render_suns(r.camera(vm, K, W, H), _suns(2), depth=True)
    with torch.no_grad():
        ref = model.render(vm, K, W, H, _suns(2)[1])
    assert torch.equal(out["rgb"][1], ref["rgb"]) and torch.equal(out["depth"], ref["depth"])
    model.backend = "torch"
    monkeypatch.undo()
    assert not Renderer(model).fast


def test_c_library_exports_the_inference_entry_points():
    lib = native_lib()
    for name in ("gs_infer_sun_prepare", "gs_infer_sun_vis", "gs_infer_sun_colors"):
        assert hasattr(lib, name)
