"""The C rasterizer against the PyTorch reference, the projection against its textbook formula."""

import numpy as np
import pytest
import torch

from splatrl.gs.raster import EPS2D, project, quat_to_rotmat, rasterize
from splatrl.render.camera import look_at

W, H = 40, 36  # not multiples of the 16-px tile or the 8-pixel vector width


def _scene(seed: int, n: int = 160):
    """Random Gaussians around the origin plus the awkward cases: behind the camera, off-screen,
    very large, very small, nearly transparent, nearly opaque."""
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g) * 0.5
    quats = torch.randn(n, 4, generator=g)
    scales = torch.exp(torch.randn(n, 3, generator=g) * 0.5 - 2.5)
    opac = torch.rand(n, generator=g) * 0.9 + 0.05
    colors = torch.rand(n, 3, generator=g)
    viewmat, K = look_at([0.3, -0.9, 0.4], 3.0, 1.0, W, H)
    cam = torch.as_tensor(-viewmat[:3, :3].T @ viewmat[:3, 3], dtype=torch.float32)
    means[0] = cam * 1.5  # behind the camera
    means[1] = cam * 0.999  # just in front of the camera centre, inside the near plane
    means[2] = torch.tensor([5.0, 5.0, 5.0])  # far off-screen
    scales[3] = 2.0  # very large: covers the whole image
    opac[3] = 0.3
    scales[4] = 1e-5  # very small: only the 0.3 px low-pass remains
    opac[5] = 0.9995  # saturates at alpha = 0.999 near its centre
    scales[5] = 0.2
    opac[6] = 0.002  # below 1/255: invisible
    return [means, quats, scales, opac, colors], viewmat, K


def _run(backend, params, viewmat, K, bg=None):
    ps = [p.clone().requires_grad_(True) for p in params]
    out = rasterize(*ps, viewmat, K, W, H, background=bg, backend=backend)
    # a loss touching every output, with pixel-varying weights so no gradient cancels by symmetry
    wgt = torch.linspace(0.2, 1.0, H * W).reshape(H, W, 1)
    loss = (out["rgb"] * wgt).sum() + 0.7 * (out["alpha"] * wgt.flip(0)).sum() + 0.05 * out["depth"].sum()
    loss.backward()
    return out, [p.grad for p in ps]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cpu_matches_torch_reference(seed):
    params, viewmat, K = _scene(seed)
    bg = [0.1, 0.2, 0.3] if seed == 1 else None
    out_c, grads_c = _run("cpu", params, viewmat, K, bg)
    out_t, grads_t = _run("torch", params, viewmat, K, bg)
    assert out_t["alpha"].max() > 0.5  # the scene is not empty
    for key in ("rgb", "alpha"):
        assert (out_c[key] - out_t[key]).abs().max() < 1e-4, key
    # depth is in metres (~3 m here): same bound relative to its size
    assert (out_c["depth"] - out_t["depth"]).abs().max() < 1e-4 * 3.0
    for name, gc, gt in zip(("means", "quats", "scales", "opacities", "colors"), grads_c, grads_t):
        assert torch.isfinite(gc).all(), name
        rel = ((gc - gt).norm() / gt.norm().clamp_min(1e-12)).item()
        assert rel < 1e-3, f"{name}: relative gradient error {rel}"
    # the culled Gaussians get no gradient at all
    for name, g in zip(("means", "opacities"), (grads_c[0], grads_c[3])):
        assert g[[0, 1, 2, 6]].abs().max() == 0, name


def test_empty_scene_gives_background():
    viewmat, K = look_at([0, 0, 1], 3.0, 1.0, W, H)
    z = torch.zeros(0, 3, requires_grad=True)
    for backend in ("cpu", "torch"):
        out = rasterize(z, torch.zeros(0, 4), torch.zeros(0, 3), torch.zeros(0), torch.zeros(0, 3), viewmat, K,
                        W, H, background=[0.25, 0.5, 0.75], backend=backend)
        assert out["rgb"].shape == (H, W, 3) and out["alpha"].shape == (H, W, 1) and out["depth"].shape == (H, W, 1)
        assert torch.allclose(out["rgb"], torch.tensor([0.25, 0.5, 0.75]).expand(H, W, 3))
        assert out["alpha"].abs().max() == 0 and out["depth"].abs().max() == 0


def test_single_gaussian_closed_form():
    """A small isotropic Gaussian on the optical axis: peak alpha = opacity, colour = alpha·c."""
    viewmat, K = look_at([0, 0, 1], 3.0, 1.0, 33, 33)
    out = rasterize(torch.zeros(1, 3), torch.tensor([[1.0, 0, 0, 0]]), torch.full((1, 3), 0.05),
                    torch.tensor([0.6]), torch.tensor([[1.0, 0.5, 0.25]]), viewmat, K, 33, 33, backend="cpu")
    # The centre projects to (16.5, 16.5), the middle of pixel (16, 16).
    assert out["alpha"][16, 16, 0].item() == pytest.approx(0.6, rel=1e-5)
    assert out["rgb"][16, 16].tolist() == pytest.approx([0.6, 0.3, 0.15], rel=1e-5)
    assert out["depth"][16, 16, 0].item() == pytest.approx(3.0, rel=1e-5)
    assert out["alpha"][16, 15, 0] < out["alpha"][16, 16, 0]


def test_projection_matches_textbook_formula():
    params, viewmat, K = _scene(3, n=20)
    means, quats, scales, opac, _ = params
    p = project(means, quats, scales, opac, torch.as_tensor(viewmat, dtype=torch.float32),
                torch.as_tensor(K, dtype=torch.float32), W, H)
    R, t = viewmat[:3, :3], viewmat[:3, 3]
    for i in range(7, 20):  # ordinary, on-screen Gaussians
        m = means[i].double().numpy()
        rot = quat_to_rotmat(quats[i : i + 1]).double().numpy()[0]
        sigma = rot @ np.diag(scales[i].double().numpy() ** 2) @ rot.T
        x, y, z = R @ m + t
        if abs(x / z) > 0.5 or abs(y / z) > 0.5:
            continue  # the Jacobian clamp applies; not the plain formula
        J = np.array([[K[0, 0] / z, 0, -K[0, 0] * x / z**2], [0, K[1, 1] / z, -K[1, 1] * y / z**2]])
        cov = J @ R @ sigma @ R.T @ J.T + EPS2D * np.eye(2)
        conic = np.linalg.inv(cov)
        np.testing.assert_allclose(p["conics"][i].double().numpy(), [conic[0, 0], conic[0, 1], conic[1, 1]], rtol=2e-4)
        np.testing.assert_allclose(p["means2d"][i].double().numpy(), [K[0, 0] * x / z + K[0, 2], K[1, 1] * y / z + K[1, 2]],
                                   rtol=1e-5)
        assert p["depths"][i].item() == pytest.approx(z, rel=1e-5)
    assert (p["radii"][[0, 1, 6]] == 0).all()  # behind / at the camera, invisible


def test_quat_to_rotmat_is_a_rotation():
    q = torch.randn(50, 4)
    Rm = quat_to_rotmat(q)
    eye = torch.eye(3).expand(50, 3, 3)
    assert torch.allclose(Rm @ Rm.transpose(1, 2), eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(Rm), torch.ones(50), atol=1e-5)
    assert torch.allclose(quat_to_rotmat(torch.tensor([[0.0, 0, 0, 1]])), torch.diag(torch.tensor([-1.0, -1, 1]))[None])


def test_cpu_backward_is_deterministic_across_thread_counts():
    params, viewmat, K = _scene(4)
    old = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        _, g1 = _run("cpu", params, viewmat, K)
        torch.set_num_threads(2)
        _, g2 = _run("cpu", params, viewmat, K)
        _, g3 = _run("cpu", params, viewmat, K)
    finally:
        torch.set_num_threads(old)
    for a, b, c in zip(g1, g2, g3):
        assert torch.equal(a, b) and torch.equal(b, c)


def test_bad_inputs_raise_naming_the_value():
    params, viewmat, K = _scene(0, n=10)
    means, quats, scales, opac, colors = params
    with pytest.raises(ValueError, match="quats"):
        rasterize(means, quats[:, :3], scales, opac, colors, viewmat, K, W, H)
    with pytest.raises(ValueError, match="backend"):
        rasterize(means, quats, scales, opac, colors, viewmat, K, W, H, backend="opengl")
    with pytest.raises(ValueError, match="width"):
        rasterize(means, quats, scales, opac, colors, viewmat, K, 0, H)
    with pytest.raises(ValueError, match="background"):
        rasterize(means, quats, scales, opac, colors, viewmat, K, W, H, background=[0.0, 1.0])
    with pytest.raises(ValueError, match="colors"):
        rasterize(means, quats, scales, opac, torch.zeros(10, 16), viewmat, K, W, H)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_gsplat_matches_cpu():
    pytest.importorskip("gsplat")
    params, viewmat, K = _scene(5)
    out_c = rasterize(*params, viewmat, K, W, H, backend="cpu")
    cuda = [p.cuda() for p in params]
    out_g = rasterize(*cuda, torch.as_tensor(viewmat).float().cuda(), torch.as_tensor(K).float().cuda(), W, H,
                      backend="gsplat")
    # gsplat bins by a 3-sigma extent instead of the exact 1/255 contour: close, not identical
    assert (out_g["rgb"].cpu() - out_c["rgb"]).abs().mean() < 1e-2


def test_render_threads_sets_and_restores_both_counts():
    from splatrl.gs import raster

    old_torch, old_raster = torch.get_num_threads(), raster.set_num_threads(0)
    try:
        torch.set_num_threads(2)
        with raster.render_threads() as n:
            assert torch.get_num_threads() == 1 and n == 2  # the rasterizer gets torch's cores
        with raster.render_threads(1) as n:
            assert n == 1
        assert torch.get_num_threads() == 2 and raster.set_num_threads(0) == 0
        with pytest.raises(RuntimeError):
            with raster.render_threads():
                raise RuntimeError("restored even on error")
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(old_torch)
        raster.set_num_threads(old_raster)
