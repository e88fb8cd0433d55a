"""The fast paths of GS training against the paths they replace: the C Adam step against
torch.optim.Adam's own (fused) step, the one-call tile lists against the step-by-step ones, the
projection's kept state against recomputing it, rendering without the depth channel, the loss on
one and on two threads, and whole trainings with each fast path against its reference."""

import pytest
import torch

from splatrl.gs import raster
from splatrl.gs.config import GSConfig
from splatrl.gs.native import lib as native_lib
from splatrl.gs.raster import _tile_lists, _tile_lists_reference, rasterize
from splatrl.gs.train import FusedAdam, _replace, photometric_loss, train
from synthetic_gs import teacher_views
from test_gs_raster import H, W, _scene

# numel not a multiple of the 8-float vector (torch's scalar tail), a scalar, and the sizes of training
SHAPES = [(1003, 3), (7,), (1,), (257, 15, 3), (4096, 4)]
LRS = [1.6e-4, 1e-3, 0.05, 2.5e-3 / 20, 0.01]


def _params(seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.nn.Parameter(torch.randn(s, generator=g)) for s in SHAPES]


def _adam(params, betas=(0.9, 0.999)):
    return FusedAdam([{"params": [p], "lr": lr, "name": f"p{i}"} for i, (p, lr) in enumerate(zip(params, LRS))],
                     betas=betas, eps=1e-15)


@pytest.mark.parametrize("betas", [(0.9, 0.999), (0.3, 0.99)])  # (0.3, .): torch's other lerp branch
@pytest.mark.parametrize("threads", [1, 2])
def test_fused_adam_is_torch_adam_bit_for_bit(betas, threads):
    """Parameters and both moments equal torch's fused Adam exactly, step after step, with gradients
    over many magnitudes, a group without a gradient now and then (no step, as torch), a state
    surgery as densification does (rows added with zero moments, rows dropped) and a checkpoint
    round trip (state_dict into a fresh optimizer)."""
    pa, pb = _params(), _params()
    oa, ob = _adam(pa, betas), _adam(pb, betas)
    g = torch.Generator().manual_seed(1)
    for it in range(24):
        for k, (a, b) in enumerate(zip(pa, pb)):
            if it % 5 == 3 and k == 1:
                a.grad = b.grad = None
                continue
            grad = torch.randn(a.shape, generator=g) * 10.0 ** float(torch.randint(-7, 2, (), generator=g))
            a.grad, b.grad = grad.clone(), grad.clone()
        with raster.render_threads(threads):
            oa.step()
            ob.step_reference()
        oa.zero_grad(set_to_none=True)
        ob.zero_grad(set_to_none=True)
        for k, (a, b) in enumerate(zip(pa, pb)):
            assert torch.equal(a, b), (it, k)
            for key in ("step", "exp_avg", "exp_avg_sq"):
                assert torch.equal(oa.state[a][key], ob.state[b][key]), (it, k, key)
        if it == 10:  # densification's surgery: append 5 rows (zero moments) and drop every third row
            for params, opt in ((pa, oa), (pb, ob)):
                model = torch.nn.Module()

                def edit(name, t, is_moment):
                    if t.dim() == 0 or t.shape[0] < 3:
                        return t
                    extra = torch.zeros_like(t[:5]) if is_moment else t[:5] + 0.5
                    full = torch.cat([t, extra])
                    return full[torch.arange(full.shape[0]) % 3 != 0]

                _replace(model, opt, edit)
                params[:] = [grp["params"][0] for grp in opt.param_groups]
        if it == 16:  # checkpoint: the state into a fresh optimizer (as train() resumes)
            state = oa.state_dict()
            oa = _adam(pa, betas)
            oa.load_state_dict(state)
    assert isinstance(oa, torch.optim.Adam)


def test_fused_adam_falls_back_to_torch_where_the_c_step_does_not_apply():
    pa, pb = _params(), _params()
    oa = FusedAdam([{"params": pa, "lr": 1e-3}], weight_decay=0.01)
    ob = torch.optim.Adam([{"params": pb, "lr": 1e-3}], weight_decay=0.01, fused=True)
    for a, b in zip(pa, pb):
        a.grad, b.grad = torch.ones_like(a), torch.ones_like(b)
    oa.step()
    ob.step()
    for a, b in zip(pa, pb):
        assert torch.equal(a, b)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("size", [(W, H), (128, 128)])
def test_one_call_tile_lists_equal_the_step_by_step_ones(seed, size):
    (means, quats, scales, opac, _), viewmat, K = _scene(seed, n=3000)
    width, height = size
    if size != (W, H):  # the same cameras at another size (principal point in the centre)
        K = K.copy()
        K[0, 2], K[1, 2] = width / 2, height / 2
    cam = raster._camera_params(torch.as_tensor(viewmat, dtype=torch.float32), torch.as_tensor(K, dtype=torch.float32),
                                width, height)
    m2, _, dp, rr = raster._ProjectCPU.apply(means, quats, scales, opac, cam)
    raster._PAIRS_HINT[0] = 0  # first call too small: the retry with the exact size
    for _ in range(2):
        off, ids = _tile_lists(m2, rr, dp, width, height)
        off_ref, ids_ref = _tile_lists_reference(m2, rr, dp, width, height)
        assert torch.equal(off, off_ref)
        n = int(off_ref[-1])
        assert n > 0 and torch.equal(ids[:n], ids_ref[:n])
    empty = torch.zeros(5, 2)
    off, _ = _tile_lists(torch.zeros(5, 2), empty, torch.ones(5), width, height)
    assert int(off[-1]) == 0


def test_projection_state_kept_from_the_forward_gives_the_recomputed_gradients(monkeypatch):
    (means, quats, scales, opac, _), viewmat, K = _scene(0, n=500)
    cam = raster._camera_params(torch.as_tensor(viewmat, dtype=torch.float32), torch.as_tensor(K, dtype=torch.float32), W, H)
    g = torch.Generator().manual_seed(3)
    ups = [torch.randn(500, 2, generator=g), torch.randn(500, 3, generator=g), torch.randn(500, generator=g)]
    grads = []
    for reuse in (True, False):
        monkeypatch.setattr(raster._ProjectCPU, "reuse_state", reuse)
        ps = [t.clone().requires_grad_() for t in (means, quats, scales)]
        m2, cn, dp, _ = raster._ProjectCPU.apply(*ps, opac, cam)
        torch.autograd.backward([m2, cn, dp], ups)
        grads.append([p.grad for p in ps])
    for a, b in zip(*grads):
        assert torch.equal(a, b)


@pytest.mark.parametrize("backend", ["cpu", "torch"])
def test_rendering_without_depth_gives_the_same_image_and_gradients(backend):
    params, viewmat, K = _scene(1)
    outs = []
    for depth in (True, False):
        ps = [p.clone().requires_grad_(True) for p in params]
        out = rasterize(*ps, viewmat, K, W, H, background=[0.1, 0.2, 0.3], backend=backend, depth=depth)
        wgt = torch.linspace(0.2, 1.0, H * W).reshape(H, W, 1)
        ((out["rgb"] * wgt).sum() + 0.7 * (out["alpha"] * wgt.flip(0)).sum()).backward()
        outs.append((out, [p.grad for p in ps]))
    (with_d, g_d), (without, g_n) = outs
    assert with_d["depth"] is not None and without["depth"] is None
    assert torch.equal(with_d["rgb"], without["rgb"]) and torch.equal(with_d["alpha"], without["alpha"])
    for a, b in zip(g_d, g_n):
        if backend == "cpu":  # the C kernels (the training path): bit for bit
            assert torch.equal(a, b)
        else:  # torch's reference composite reduces 4 channels (colours + depth) or 3: under ATen's
            # AVX2 kernels (the pinned numeric recipe) their gradients differ in the last bits (1e-7 of
            # the largest); under AVX-512 they happened to agree
            torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7 * float(a.abs().max()))


def test_photometric_loss_does_not_depend_on_the_thread_count():
    g = torch.Generator().manual_seed(0)
    target = torch.rand(45, 37, 3, generator=g)
    pred = (target + 0.2 * torch.randn(45, 37, 3, generator=g)).clamp(0, 1).requires_grad_()
    out = []
    for n in (1, 2, 3):
        pred.grad = None
        with raster.render_threads(n):
            loss, l1 = photometric_loss(pred, target, 0.2)
            (loss + 0.5 * l1).backward()
        out.append((loss.detach(), l1.detach(), pred.grad.clone()))
    for o in out[1:]:
        for a, b in zip(out[0], o):
            assert torch.equal(a, b)
    # with l1 unused (as in training) its output gets no gradient term at all
    pred.grad = None
    loss, _ = photometric_loss(pred, target, 0.2)
    loss.backward()
    ref = pred.grad.clone()
    pred.grad = None
    loss, l1 = photometric_loss(pred, target, 0.2)
    (loss + 0.0 * l1).backward()
    assert torch.equal(pred.grad, ref)


def _train_params(monkeypatch, fast: bool):
    """Parameters after a short training with densification, pruning and an opacity reset (state
    surgery between Adam steps), through every fast path or through every reference path."""
    if not fast:
        monkeypatch.setattr(FusedAdam, "step", FusedAdam.step_reference)
        monkeypatch.setattr(raster, "_tile_lists", _tile_lists_reference)
        monkeypatch.setattr(raster._ProjectCPU, "reuse_state", False)
        orig = raster.rasterize
        monkeypatch.setattr(raster, "rasterize", lambda *a, **k: orig(*a, **{**k, "depth": True}))
        import splatrl.gs.model as gs_model
        monkeypatch.setattr(gs_model, "rasterize", raster.rasterize)
    views = teacher_views(n_views=8, size=40, n_gaussians=80, seed=0)
    cfg = dict(iterations=30, init_points=500, densify_from=4, densify_interval=6, densify_until=26,
               opacity_reset_interval=15, sh_degree_interval=5, log_interval=10, backend="cpu")
    model, curve = train(views, GSConfig.default(**cfg), seed=2, progress=False)
    monkeypatch.undo()
    return {k: p.detach().clone() for k, p in model.named_parameters()}, curve


def test_training_through_the_fast_paths_learns_exactly_what_the_references_learn(monkeypatch):
    """Fixed seed, 30 iterations with two densifications, an opacity reset and the SH degree rising:
    every parameter group ends bit for bit where the reference paths (torch's Adam step, the
    step-by-step tile lists, the recomputed projection state, the depth channel composited) take it."""
    fast, curve_fast = _train_params(monkeypatch, fast=True)
    ref, curve_ref = _train_params(monkeypatch, fast=False)
    assert set(fast) == set(ref) and fast["means"].shape[0] != 500  # densification changed the count
    for k in ref:
        assert torch.equal(fast[k], ref[k]), k
    assert curve_fast["loss"].tolist() == curve_ref["loss"].tolist()


def test_c_library_exports_the_fast_path_entry_points():
    lib = native_lib()
    for name in ("gs_adam_step", "gs_tile_lists", "gs_project_state_floats"):
        assert hasattr(lib, name)
    assert lib.gs_project_state_floats() > 0


@pytest.mark.parametrize("radii_cols", [2, 1])  # [N,2] (cpu, gsplat >= 1.5) and [1,N] (older gsplat)
def test_densifier_statistics_equal_the_whole_row_reductions(radii_cols):
    from splatrl.gs.config import GSConfig
    from splatrl.gs.train import Densifier

    n, g = 3000, torch.Generator().manual_seed(0)
    d = Densifier(GSConfig.default(), 1.0, n)
    sums, counts, radius = torch.zeros(n), torch.zeros(n), torch.zeros(n)
    for _ in range(3):
        m2 = torch.zeros(n, 2, requires_grad=True)
        m2.grad = torch.randn(n, 2, generator=g) * 1e-3
        radii = torch.rand(n, 2, generator=g) * 4 * (torch.rand(n, 2, generator=g) > 0.2)
        radii = radii if radii_cols == 2 else radii[:, :1].reshape(1, n)
        d.observe({"means2d": m2, "radii": radii}, 64, 48)
        r = radii.reshape(n, -1).float()
        visible = (r > 0).all(-1)
        gn = (m2.grad * torch.tensor([32.0, 24.0])).norm(dim=-1)
        sums += torch.where(visible, gn, torch.zeros_like(gn))
        counts += visible.float()
        radius = torch.maximum(radius, r.max(-1).values)
    assert torch.equal(d.grad_sum, sums) and torch.equal(d.count, counts) and torch.equal(d.max_radius, radius)
