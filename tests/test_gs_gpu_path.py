"""The GPU path without a GPU: gsplat's output layouts (packed / unpacked) through
``raster._rasterize_gsplat`` and ``Densifier.observe`` with a stand-in for gsplat's ``rasterization``,
backend resolution of saved models, and the device choice."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from splatrl.gs import raster
from splatrl.gs.config import GSConfig
from splatrl.gs.model import GaussianModel
from splatrl.gs.train import Densifier

W, H = 40, 32


def fake_rasterization(means, quats, scales, opacities, colors, viewmats, Ks, width, height, *, near_plane, eps2d,
                       render_mode, packed=True, backgrounds=None, radii_per_axis=True):
    """A CPU stand-in for ``gsplat.rasterization`` with its documented layouts (one camera, C = 1):

    returns (colors [C,H,W,D(+1)], alphas [C,H,W,1], meta). In "RGB+D"/"RGB+ED" the depth is
    composited as an extra channel and gsplat itself appends a zero to ``backgrounds`` [C,D] for
    it; "RGB+ED" divides that channel by alpha. Unpacked: meta means2d [C,N,2], radii [C,N,2]
    (``radii_per_axis=False``: [C,N], gsplat < 1.5), culled Gaussians radii 0, no gaussian_ids.
    Packed: means2d [nnz,2], radii [nnz,2], camera_ids / gaussian_ids [nnz] of the visible ones.
    The image is the torch backend's, so it is differentiable w.r.t. means2d.
    """
    assert render_mode in ("RGB", "RGB+D", "RGB+ED")
    C = viewmats.shape[0]
    assert C == 1 and Ks.shape == (1, 3, 3)
    D = colors.shape[-1]
    if backgrounds is not None and tuple(backgrounds.shape) != (C, D):
        raise AssertionError(f"backgrounds must be [C, D] = {(C, D)}, got {tuple(backgrounds.shape)}")
    proj = raster.project(means, quats, scales, opacities, viewmats[0], Ks[0], width, height)
    radii = torch.ceil(proj["radii"]).to(torch.int32)  # gsplat: integer pixel radii
    visible = (radii > 0).all(-1)
    cols = colors
    bgs = backgrounds
    if render_mode != "RGB":
        cols = torch.cat([colors, proj["depths"][:, None]], -1)
        if bgs is not None:
            bgs = torch.cat([bgs, torch.zeros(C, 1)], -1)
    if packed:
        ids = torch.nonzero(visible).squeeze(1)
        means2d = proj["means2d"][ids]  # [nnz, 2]
        m2, sel = means2d, ids
        meta = {"means2d": means2d, "radii": radii[ids], "gaussian_ids": ids.int(),
                "camera_ids": torch.zeros_like(ids, dtype=torch.int32)}
    else:
        means2d = proj["means2d"][None]  # [1, N, 2]
        m2, sel = means2d[0], torch.arange(means.shape[0])
        meta = {"means2d": means2d, "radii": radii[None] if radii_per_axis else radii.amax(-1)[None]}
    img, alpha = raster._composite_torch(m2, proj["conics"][sel], opacities[sel], cols[sel], proj["radii"][sel],
                                         proj["depths"][sel], width, height)
    if bgs is not None:
        img = img + (1 - alpha) * bgs[0]
    if render_mode == "RGB+ED":
        img = torch.cat([img[..., :D], img[..., D:] / alpha.clamp_min(1e-10)], -1)
    meta.update(width=width, height=height, n_cameras=C)
    return img[None], alpha[None], meta


def scene(seed: int = 0, n: int = 60):
    """Gaussians in front of a camera at the origin, a few behind it or transparent (culled)."""
    g = torch.Generator().manual_seed(seed)
    means = torch.cat([(torch.rand(n, 2, generator=g) - 0.5) * 1.6, 2 + torch.rand(n, 1, generator=g)], 1)
    means[:5, 2] = -1.0  # behind the camera
    opac = 0.2 + 0.7 * torch.rand(n, generator=g)
    opac[5:8] = 1e-3  # below 1/255: culled
    quats = torch.randn(n, 4, generator=g)
    scales = 0.03 + 0.08 * torch.rand(n, 3, generator=g)
    colors = torch.rand(n, 3, generator=g)
    K = torch.tensor([[40.0, 0, W / 2], [0, 40.0, H / 2], [0, 0, 1]])
    return means, quats, scales, opac, colors, torch.eye(4), K


@pytest.fixture
def stand_in(monkeypatch):
    calls = []

    def install(**extra):
        def fn(*args, **kwargs):
            calls.append(kwargs)
            return fake_rasterization(*args, **kwargs, **extra)

        monkeypatch.setattr(raster, "_gsplat_rasterization", lambda: fn)
        return calls

    return install


@pytest.mark.parametrize("packed", [False, True])
@pytest.mark.parametrize("background", [None, (0.2, 0.5, 0.9)])
def test_gsplat_outputs_match_torch_backend(stand_in, packed, background):
    calls = stand_in()
    means, quats, scales, opac, colors, vm, K = scene()
    bg = None if background is None else torch.tensor(background)
    out = raster._rasterize_gsplat(means, quats, scales, opac, colors, vm, K, W, H, bg, packed=packed)
    ref = raster.rasterize(means, quats, scales, opac, colors, vm, K, W, H, background=bg, backend="torch")
    assert calls[0]["render_mode"] == "RGB+ED" and calls[0]["packed"] is packed
    assert out["rgb"].shape == (H, W, 3) and out["alpha"].shape == (H, W, 1) and out["depth"].shape == (H, W, 1)
    assert float(ref["alpha"].max()) > 0.5  # the scene is not empty
    for key in ("rgb", "alpha", "depth"):
        torch.testing.assert_close(out[key], ref[key], atol=1e-5, rtol=1e-5)
    if bg is not None:  # where nothing is hit, the background shows (no stray depth channel)
        empty = ref["alpha"][..., 0] == 0
        assert bool(empty.any())
        torch.testing.assert_close(out["rgb"][empty], bg.expand(int(empty.sum()), 3))
    n_vis = int((ref["radii"] > 0).all(-1).sum())
    assert 0 < n_vis < means.shape[0]
    if packed:
        assert out["means2d"].shape == (n_vis, 2) and out["gaussian_ids"].shape == (n_vis,)
    else:
        assert out["means2d"].shape == (1, means.shape[0], 2) and out["gaussian_ids"] is None


def test_gsplat_default_is_unpacked(stand_in):
    calls = stand_in()
    means, quats, scales, opac, colors, vm, K = scene()
    raster._rasterize_gsplat(means, quats, scales, opac, colors, vm, K, W, H, None)
    assert calls[0]["packed"] is raster.GSPLAT_PACKED is False


def test_gsplat_backend_needs_cuda_tensors():
    means, quats, scales, opac, colors, vm, K = scene()
    with pytest.raises(ValueError, match="needs CUDA tensors"):
        raster.rasterize(means, quats, scales, opac, colors, vm, K, W, H, backend="gsplat")


def _observe(out, n):
    d = Densifier(GSConfig.default(), extent=1.0, n=n)
    (out["rgb"].sum() + out["alpha"].sum()).backward()
    d.observe(out, W, H)
    return d


@pytest.mark.parametrize("layout", ["packed", "unpacked", "unpacked_scalar_radii"])
def test_densifier_counts_exactly_the_visible_gaussians(stand_in, layout):
    stand_in(radii_per_axis=layout != "unpacked_scalar_radii")
    means, quats, scales, opac, colors, vm, K = scene()
    n = means.shape[0]
    means.requires_grad_(True)
    out = raster._rasterize_gsplat(means, quats, scales, opac, colors, vm, K, W, H, None, packed=layout == "packed")
    out["means2d"].retain_grad()
    d = _observe(out, n)

    # reference: the CPU backend's own layout ([N,2], culled radii 0)
    means2 = means.detach().clone().requires_grad_(True)
    ref = raster.rasterize(means2, quats, scales, opac, colors, vm, K, W, H, backend="torch")
    ref["means2d"].retain_grad()
    d_ref = _observe(ref, n)

    visible = (ref["radii"] > 0).all(-1)
    assert 0 < int(visible.sum()) < n
    torch.testing.assert_close(d.count, visible.float())
    assert bool((d.grad_sum[~visible] == 0).all()) and bool((d.max_radius[~visible] == 0).all())
    torch.testing.assert_close(d.grad_sum, d_ref.grad_sum, atol=1e-6, rtol=1e-4)
    assert bool((d.grad_sum[visible] > 0).any())
    torch.testing.assert_close(d.max_radius, torch.ceil(ref["radii"]).amax(-1))


def test_densifier_packed_scatters_repeated_views(stand_in):
    stand_in()
    means, quats, scales, opac, colors, vm, K = scene()
    n = means.shape[0]
    d, once = Densifier(GSConfig.default(), extent=1.0, n=n), Densifier(GSConfig.default(), extent=1.0, n=n)
    for k in range(2):
        out = raster._rasterize_gsplat(means.clone().requires_grad_(True), quats, scales, opac, colors, vm, K, W, H,
                                       None, packed=True)
        out["means2d"].retain_grad()
        out["rgb"].sum().backward()
        d.observe(out, W, H)
        if k == 0:
            once.observe(out, W, H)
    expect = torch.zeros(n)
    expect[out["gaussian_ids"].long()] = 2.0
    torch.testing.assert_close(d.count, expect)
    torch.testing.assert_close(d.grad_sum, 2 * once.grad_sum)
    torch.testing.assert_close(d.max_radius, once.max_radius)


def test_densifier_rejects_packed_output_without_ids(stand_in):
    stand_in()
    means, quats, scales, opac, colors, vm, K = scene()
    means.requires_grad_(True)
    out = raster._rasterize_gsplat(means, quats, scales, opac, colors, vm, K, W, H, None, packed=True)
    out["means2d"].retain_grad()
    out["rgb"].sum().backward()
    out["gaussian_ids"] = None
    with pytest.raises(ValueError, match="packed output needs gaussian_ids"):
        Densifier(GSConfig.default(), extent=1.0, n=means.shape[0]).observe(out, W, H)


# ---------------------------------------------------------------------------------------- saved models
def _model(backend: str) -> GaussianModel:
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(80, 3)) * 0.3
    return GaussianModel.from_points(pts, rng.uniform(size=(80, 3)), opacity=0.6, sh_degree=1, backend=backend)


def test_gsplat_model_loads_and_renders_on_cpu_like_a_cpu_model(tmp_path):
    _model("gsplat").save(tmp_path / "g.pt")
    _model("cpu").save(tmp_path / "c.pt")
    g, c = GaussianModel.load(tmp_path / "g.pt"), GaussianModel.load(tmp_path / "c.pt")
    assert g.backend == "gsplat" and g.render_backend == "cpu" and c.render_backend == "cpu"
    vm = np.eye(4)
    vm[2, 3] = 2.0
    K = np.array([[40.0, 0, W / 2], [0, 40.0, H / 2], [0, 0, 1]])
    sun = np.array([0.3, -0.5, 0.8])
    with torch.no_grad():
        rg, rc = g.render(vm, K, W, H, sun), c.render(vm, K, W, H, sun)
    assert float(rc["alpha"].max()) > 0.1
    assert torch.equal(rg["rgb"], rc["rgb"]) and torch.equal(rg["depth"], rc["depth"])
    g.save(tmp_path / "g2.pt")  # the preference survives a round trip
    assert GaussianModel.load(tmp_path / "g2.pt").backend == "gsplat"


def test_load_auto_device_stays_on_cpu_without_cuda(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    _model("gsplat").save(tmp_path / "g.pt")
    assert GaussianModel.load(tmp_path / "g.pt", device="auto").means.device.type == "cpu"


def test_unknown_backend_is_rejected():
    with pytest.raises(ValueError, match="backend must be one of"):
        _model("cuda")


@pytest.mark.parametrize("gsplat", [True, False])
def test_resolve_backend(monkeypatch, gsplat):
    monkeypatch.setattr(raster, "gsplat_available", lambda: gsplat)
    for pref in ("auto", "cpu", "gsplat"):
        assert raster.resolve_backend(pref, "cpu") == "cpu"
    assert raster.resolve_backend("torch", "cpu") == "torch"
    cuda_choice = "gsplat" if gsplat else "torch"
    assert raster.resolve_backend("auto", "cuda") == cuda_choice
    assert raster.resolve_backend("gsplat", "cuda") == cuda_choice
    assert raster.resolve_backend("torch", "cuda") == "torch"
    with pytest.raises(ValueError, match="CPU tensors"):
        raster.resolve_backend("cpu", "cuda")
    with pytest.raises(ValueError, match="backend must be one of"):
        raster.resolve_backend("cuda", "cpu")


# ---------------------------------------------------------------------------------------- devices
@pytest.mark.parametrize("cuda", [True, False])
@pytest.mark.parametrize("gsplat", [True, False])
def test_training_and_render_device(monkeypatch, cuda, gsplat):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    monkeypatch.setattr(raster, "gsplat_available", lambda: gsplat)
    want = "cuda" if cuda else "cpu"
    for strict in (True, False):  # training (strict) and rendering a saved model
        assert raster.resolve_device("auto", strict).type == want  # with gsplat, or the torch backend on CUDA
        assert raster.resolve_device("cpu", strict).type == "cpu" and raster.resolve_device("torch", strict).type == "cpu"
    if cuda and gsplat:
        assert raster.resolve_device("gsplat", strict=True).type == "cuda"
    else:
        missing = " and ".join(w for w, ok in (("CUDA", cuda), ("the gsplat package", gsplat)) if not ok)
        with pytest.raises(RuntimeError, match=f"gs.backend 'gsplat' needs CUDA and the gsplat package; missing: {missing}$"):
            raster.resolve_device("gsplat", strict=True, setting="gs.backend")
    with pytest.raises(ValueError, match="gs.backend must be one of"):
        raster.resolve_device("cuda", strict=True, setting="gs.backend")
    with pytest.raises(ValueError, match="^backend must be one of"):
        raster.resolve_device("cuda")
    assert raster.resolve_device("gsplat").type == want  # a gsplat model renders on CPU without CUDA


def test_training_refuses_gsplat_without_cuda(monkeypatch):
    """train() resolves its device strictly, naming the config's setting."""
    from splatrl.gs.config import GSConfig
    from splatrl.gs.train import train
    from synthetic_gs import teacher_views

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    views = teacher_views(n_views=2, size=16, n_gaussians=10, seed=0)
    with pytest.raises(RuntimeError, match="gs.backend 'gsplat' needs CUDA and the gsplat package; missing: CUDA"):
        train(views, GSConfig.default(iterations=1, init_points=20, backend="gsplat"), seed=0, progress=False)
