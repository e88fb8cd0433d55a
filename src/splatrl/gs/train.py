"""3DGS training on posed images under known Sun directions.

``train`` reads top to bottom like the 3DGS recipe: initial points, Adam groups with the 3DGS
learning rates (means decaying exponentially), one random training image per step, loss
(1-λ)·L1 + λ·(1-SSIM), and the growth policy (:class:`Densifier`: clone/split by view-space
gradient, prune, opacity reset) called at fixed hooks, plus the SH-degree schedule.
It takes any :class:`splatrl.render.dataset.Views` (coarse views, or coarse + policy captures).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from splatrl.core.checkpoint import load_checkpoint, save_checkpoint
from splatrl.core.image import psnr, psnr_from_mse
from splatrl.gs import native, raster
from splatrl.gs.config import GSConfig
from splatrl.gs.model import GaussianModel, SH_C0
from splatrl.gs.raster import quat_to_rotmat

GS_CURVE_COLUMNS = ("iteration", "loss", "l1", "psnr_train", "psnr_eval", "n_gaussians", "elapsed_s")


# ---------------------------------------------------------------------------------------- loss
@functools.lru_cache(maxsize=4)
def _window(size: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """The normalised 1D Gaussian window [size] of :func:`_blur_matrix`'s bands."""
    x = torch.arange(size, dtype=torch.float32) - (size - 1) / 2
    g = torch.exp(-(x**2) / (2 * sigma**2))
    return g / g.sum()


@functools.lru_cache(maxsize=8)
def _blur_matrix(n: int, size: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """[n,n] banded matrix of the 1D Gaussian window (zero padding at the borders): B @ img @ Bᵀ is
    the 11x11 Gaussian blur of 3DGS's SSIM, as two GEMMs (much faster than conv2d on CPU)."""
    g = _window(size, sigma)
    i = torch.arange(n)
    d = i[None, :] - i[:, None] + (size - 1) // 2
    return torch.where((d >= 0) & (d < size), g[d.clamp(0, size - 1)], torch.zeros(()))


def ssim(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean SSIM of two images [H,W,3] in [0,1] (11x11 Gaussian window, σ = 1.5, as 3DGS)."""
    H, W, _ = pred.shape
    x, y = pred.permute(2, 0, 1), target.permute(2, 0, 1)
    stats = _blur_matrix(H).to(x) @ torch.cat([x, y, x * x, y * y, x * y]) @ _blur_matrix(W).to(x).T
    mu_x, mu_y, xx, yy, xy = stats.split(3)
    sxx, syy, sxy = xx - mu_x**2, yy - mu_y**2, xy - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2))
    return s.mean()


class _PhotometricLossCPU(torch.autograd.Function):
    """:func:`photometric_loss_reference` by the C library (csrc/loss.c: separable SSIM blur, the
    gradient computed with the loss, on the rasterizer's threads); returns (loss, l1),
    differentiable w.r.t. pred."""

    @staticmethod
    def forward(ctx, pred, target, ssim_lambda):
        H, W, _ = pred.shape
        p, t = pred.detach().float().contiguous(), target.detach().float().contiguous()
        out = torch.empty(3, dtype=torch.float64)
        want = ctx.needs_input_grad[0]
        g_loss, g_l1 = (torch.empty_like(p), torch.empty_like(p)) if want else (None, None)
        win = _window()
        rc = native.lib().gs_photometric_loss(
            H, W, p.data_ptr(), t.data_ptr(), win.data_ptr(), win.numel() // 2, float(ssim_lambda), out.data_ptr(),
            g_loss.data_ptr() if want else None, g_l1.data_ptr() if want else None, native.threads())
        if rc != 0:
            raise MemoryError("gs_photometric_loss: out of memory")
        ctx.save_for_backward(g_loss, g_l1)
        ctx.set_materialize_grads(False)  # an unused output (l1, in training) gets no zeros multiplied in
        return out[0].float(), out[1].float()

    @staticmethod
    def backward(ctx, gl, gl1):
        g_loss, g_l1 = ctx.saved_tensors
        terms = [g * w for g, w in ((g_loss, gl), (g_l1, gl1)) if w is not None]
        if not terms:
            return None, None, None
        return (terms[0] if len(terms) == 1 else terms[0] + terms[1]), None, None


def photometric_loss_reference(pred: torch.Tensor, target: torch.Tensor, ssim_lambda: float):
    """(1-λ)·L1 + λ·(1-SSIM) of images [H,W,3] by torch ops; returns (loss, l1)."""
    l1 = (pred - target).abs().mean()
    return (1 - ssim_lambda) * l1 + ssim_lambda * (1 - ssim(pred, target)), l1


def photometric_loss(pred: torch.Tensor, target: torch.Tensor, ssim_lambda: float):
    """(1-λ)·L1 + λ·(1-SSIM) of images [H,W,3] in [0,1]; returns (loss, l1), 0-d tensors.

    On CPU with 3 channels this is the C kernel (one call for loss and gradient instead of ~30
    autograd nodes around two banded GEMMs); :func:`photometric_loss_reference` is the torch form
    it is tested against, and what CUDA uses."""
    if pred.is_cuda or pred.dim() != 3 or pred.shape[-1] != 3 or tuple(target.shape) != tuple(pred.shape):
        return photometric_loss_reference(pred, target, ssim_lambda)
    return _PhotometricLossCPU.apply(pred, target, ssim_lambda)


# ---------------------------------------------------------------------------------------- init
def backproject_depths(views, max_points: int | None = None, rng: np.random.Generator | None = None):
    """World points [M,3], their pixel colours [M,3] and unit directions towards the camera that saw
    them [M,3], from every foreground pixel of the views' depth maps (camera-z depth, 0 = background).
    With ``max_points`` a uniform random subset of that size is returned."""
    pts, cols, dirs = [], [], []
    H, W = views.height, views.width
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    for i in range(len(views)):
        m = views.depths[i] > 0
        if not m.any():
            continue
        K = views.Ks[i].astype(np.float64)
        z = views.depths[i][m].astype(np.float64)
        p_cam = np.stack([(u[m] - K[0, 2]) / K[0, 0] * z, (v[m] - K[1, 2]) / K[1, 1] * z, z], 1)
        R, t = views.viewmats[i][:3, :3].astype(np.float64), views.viewmats[i][:3, 3].astype(np.float64)
        p = (p_cam - t) @ R  # R^T (p_cam - t), row-wise
        c = -R.T @ t
        d = c[None, :] - p
        pts.append(p)
        cols.append(views.images[i][m])
        dirs.append(d / np.linalg.norm(d, axis=1, keepdims=True))
    if not pts:
        raise ValueError("backproject_depths: no view has foreground depth (all depth maps are 0)")
    pts, cols, dirs = np.concatenate(pts), np.concatenate(cols), np.concatenate(dirs)
    if max_points is not None and pts.shape[0] > max_points:
        rng = rng if rng is not None else np.random.default_rng(0)
        idx = np.sort(rng.choice(pts.shape[0], size=max_points, replace=False))
        pts, cols, dirs = pts[idx], cols[idx], dirs[idx]
    return pts.astype(np.float32), cols.astype(np.float32), dirs.astype(np.float32)


def scene_bound(views) -> float:
    """Radius [m] of the sphere around the origin that the cameras frame (zoom framing: the image's
    half-width at the target centre's distance)."""
    centres = -np.einsum("nji,nj->ni", views.viewmats[:, :3, :3], views.viewmats[:, :3, 3])
    dist = np.linalg.norm(centres, axis=1)
    half = 0.5 * min(views.width, views.height) / views.Ks[:, 0, 0]
    return float(np.median(dist * half))


def initial_model(views, cfg: GSConfig, rng: np.random.Generator, extra_points=None) -> tuple[GaussianModel, float]:
    """The starting Gaussians and the scene extent [m] (radius of the initial cloud), which scales
    the means' learning rate and the split/prune size thresholds. ``extra_points``: (points [M,3],
    colours [M,3], unit directions towards their cameras [M,3]) appended to the depth-seeded ones
    (``gs.init: depth``; e.g. a refinement's structure-from-motion points), or None."""
    kw = dict(opacity=cfg.init_opacity, appearance=cfg.appearance, sh_degree=cfg.sh_degree,
              sun_vis_degree=cfg.sun_vis_degree, specular_exponent=cfg.specular_exponent, backend=cfg.backend)
    if extra_points is not None and cfg.init != "depth":
        raise ValueError(f"train: extra initial points need gs.init 'depth', got {cfg.init!r}")
    if cfg.init == "depth":
        pts, cols, dirs = backproject_depths(views, cfg.init_points, rng)
        if extra_points is not None and len(extra_points[0]):
            pts, cols, dirs = (np.concatenate([a, np.asarray(b, np.float32).reshape(-1, 3)])
                               for a, b in zip((pts, cols, dirs), extra_points))  # fmt: skip
        # "sun" albedo starts mid-grey: pixel colours mix albedo with the (unknown) shading.
        base = cols if cfg.appearance == "sh" else np.full_like(cols, 0.5)
        model = GaussianModel.from_points(pts, base, normals=dirs, **kw)
        extent = float(np.linalg.norm(pts, axis=1).max())
    else:
        r = scene_bound(views)
        d = rng.normal(size=(cfg.init_points, 3))
        pts = d / np.linalg.norm(d, axis=1, keepdims=True) * r * rng.random((cfg.init_points, 1)) ** (1 / 3)
        model = GaussianModel.from_points(pts, np.full_like(pts, 0.5), **kw)
        extent = r
    if cfg.init_perturb_ulp:
        with torch.no_grad():
            model.means.copy_(perturb_ulp(model.means, cfg.init_perturb_ulp))
    return model, max(extent, 1e-3)


def perturb_ulp(x: torch.Tensor, ulps: int) -> torch.Tensor:
    """``x`` with every entry moved ``ulps`` units in the last place of its dtype (towards +inf
    for ulps > 0, -inf for ulps < 0): the smallest change its floats can make."""
    out = x.clone()
    toward = torch.full_like(out, math.inf if ulps > 0 else -math.inf)
    for _ in range(abs(int(ulps))):
        out = torch.nextafter(out, toward)
    return out


# ---------------------------------------------------------------------------------------- optimizer
class FusedAdam(torch.optim.Adam):
    """``torch.optim.Adam(..., fused=True)`` whose step on CPU float32 parameters is one call of the
    C library for all parameter groups (csrc/adam.c, on the rasterizer's threads) instead of one
    single-threaded torch kernel per group: the same arithmetic as torch's fused CPU kernel, the same
    per-parameter state (``step``, ``exp_avg``, ``exp_avg_sq``), so ``state_dict`` / checkpoints and
    the densifier's state surgery (:func:`_replace`) are unchanged. Anything the C step does not
    cover (CUDA, other dtypes, amsgrad, maximize, weight decay, a closure, a tensor lr) runs
    torch's step, which is also :meth:`step_reference`, the reference the tests compare against."""

    def __init__(self, params, lr: float = 1e-3, betas=(0.9, 0.999), eps: float = 1e-8, **kw):
        super().__init__(params, lr=lr, betas=betas, eps=eps, fused=True, **kw)

    @torch.no_grad()
    def step_reference(self, closure=None):
        """torch.optim.Adam's own (fused) step."""
        return super().step(closure)

    def _c_step_applies(self) -> bool:
        for group in self.param_groups:
            if (group["amsgrad"] or group["maximize"] or group["weight_decay"] != 0 or group["capturable"]
                    or group["differentiable"] or torch.is_tensor(group["lr"]) or torch.is_tensor(group["betas"][0])):
                return False
            for p in group["params"]:
                if p.grad is None:
                    continue
                g = p.grad
                if (p.is_cuda or p.dtype != torch.float32 or g.dtype != torch.float32 or g.is_sparse
                        or not p.is_contiguous() or not g.is_contiguous() or g.shape != p.shape):
                    return False
                st = self.state.get(p)
                if st and not all(st[k].is_contiguous() and st[k].dtype == torch.float32
                                  for k in ("exp_avg", "exp_avg_sq")):
                    return False
        return True

    @torch.no_grad()
    def step(self, closure=None):
        if closure is not None or not self._c_step_applies():
            return super().step(closure)
        cols = {k: [] for k in ("numel", "p", "g", "m", "v", "lr", "step", "beta1", "beta2", "eps")}
        steps = []
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is None:
                    continue
                st = self.state[p]
                if len(st) == 0:  # lazy initialisation, as torch.optim.Adam._init_group (fused)
                    st["step"] = torch.zeros((), dtype=torch.float32, device=p.device)
                    st["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    st["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                steps.append(st["step"])
                b1, b2 = group["betas"]
                for k, v in (("numel", p.numel()), ("p", p.data_ptr()), ("g", p.grad.data_ptr()),
                             ("m", st["exp_avg"].data_ptr()), ("v", st["exp_avg_sq"].data_ptr()),
                             ("lr", float(group["lr"])), ("beta1", float(b1)), ("beta2", float(b2)),
                             ("eps", float(group["eps"]))):
                    cols[k].append(v)
        if not steps:
            return None
        torch._foreach_add_(steps, 1)  # as torch: the count is incremented before the update
        cols["step"] = [float(s) for s in steps]
        lib = native.lib()
        # one call per run of tensors that share betas and eps (in training: all of them)
        i = 0
        while i < len(steps):
            j = i + 1
            key = (cols["beta1"][i], cols["beta2"][i], cols["eps"][i])
            while j < len(steps) and j - i < 64 and (cols["beta1"][j], cols["beta2"][j], cols["eps"][j]) == key:
                j += 1
            ints = np.array([cols[k][i:j] for k in ("numel", "p", "g", "m", "v")], dtype=np.int64)
            dbls = np.array([cols["lr"][i:j], cols["step"][i:j]], dtype=np.float64)
            lib.gs_adam_step(j - i, *(ints[r].ctypes.data for r in range(5)), dbls[0].ctypes.data,
                             dbls[1].ctypes.data, *key, native.threads())
            i = j
        return None


def make_optimizer(model: GaussianModel, cfg: GSConfig, extent: float) -> FusedAdam:
    """Adam with one parameter group per parameter (named), at the 3DGS learning rates."""
    lrs = {"means": cfg.lr_means * extent, "log_scales": cfg.lr_scales, "quats": cfg.lr_quats,
           "opacity_logits": cfg.lr_opacities, "sh_dc": cfg.lr_color, "albedo_logits": cfg.lr_color,
           "sh_rest": cfg.lr_sh_rest, "normals": cfg.lr_normals, "sun_vis": cfg.lr_sun_vis,
           "specular_logits": cfg.lr_specular}
    groups = [{"params": [p], "lr": lrs[name], "name": name} for name, p in model.named_parameters()]
    return FusedAdam(groups, eps=1e-15)


def means_lr(cfg: GSConfig, extent: float, step: int) -> float:
    """Exponential decay of the means' learning rate from lr_means to lr_means_final (× extent)."""
    t = min(max(step / max(cfg.iterations, 1), 0.0), 1.0)
    return extent * math.exp((1 - t) * math.log(cfg.lr_means) + t * math.log(cfg.lr_means_final))


def _replace(model: GaussianModel, opt: torch.optim.Adam, edit) -> None:
    """Swap every parameter p (named ``name``) for ``edit(name, p, is_moment)`` and carry Adam's
    moments through the same edit (``is_moment``: new rows must start at 0, not at a value)."""
    for group in opt.param_groups:
        old, name = group["params"][0], group["name"]
        new = torch.nn.Parameter(edit(name, old.detach(), False))
        state = opt.state.pop(old, None)
        if state:
            opt.state[new] = {k: (edit(name, v, True) if torch.is_tensor(v) and v.shape == old.shape else v)
                              for k, v in state.items()}
        group["params"][0] = new
        setattr(model, name, new)


class Densifier:
    """The 3DGS growth policy: accumulate view-space gradients, clone/split, prune, reset opacity.

    Its state is :data:`STATE`, per-Gaussian statistics [N] since the last densification:
    ``grad_sum`` (summed view-space gradient norms), ``count`` (views that saw the Gaussian) and
    ``max_radius`` (largest screen radius, px)."""

    STATE = ("grad_sum", "count", "max_radius")

    def __init__(self, cfg: GSConfig, extent: float, n: int, device: torch.device | str = "cpu"):
        self.cfg, self.extent, self.device = cfg, extent, torch.device(device)
        self._reset_stats(n)

    def _reset_stats(self, n: int) -> None:
        for name in self.STATE:
            setattr(self, name, torch.zeros(n, device=self.device))

    def state_dict(self) -> dict:
        """The statistics of :data:`STATE` as CPU copies (a checkpoint's ``densifier`` entry)."""
        return {name: getattr(self, name).cpu().clone() for name in self.STATE}

    def load_state_dict(self, state: dict) -> None:
        """Set the statistics to copies of a :meth:`state_dict`'s, on this densifier's device
        (:meth:`observe` updates them in place)."""
        for name in self.STATE:
            setattr(self, name, state[name].to(self.device, copy=True))

    def observe(self, out: dict, width: int, height: int) -> None:
        """Accumulate after backward: |∂L/∂means2d| in NDC units (× W/2, H/2) of visible Gaussians
        (radii > 0), one count per view, and the largest screen radius [px].

        ``out`` is a :func:`splatrl.gs.raster.rasterize` result in one of two layouts:
        all N Gaussians (means2d [N,2] or gsplat's unpacked [1,N,2]; radii [N,2], [1,N,2] or [1,N],
        culled ones 0; gaussian_ids None), or gsplat's packed layout (means2d [nnz,2], radii
        [nnz,2] or [nnz], gaussian_ids [nnz] the Gaussian of each row), scattered by id.
        """
        g = out["means2d"].grad
        if g is None:
            return
        n = self.grad_sum.shape[0]
        ids = out.get("gaussian_ids")
        if ids is not None:  # packed: rows of the visible Gaussians only
            ids = ids.reshape(-1).long()
            nnz = ids.numel()
            if g.numel() != 2 * nnz or out["radii"].shape[0] != nnz:
                raise ValueError(f"packed means2d.grad {tuple(g.shape)} / radii {tuple(out['radii'].shape)} "
                                 f"do not match gaussian_ids [{nnz}]")
            radii = out["radii"].reshape(nnz, -1).float()
            visible = (radii > 0).all(-1)
            gn = (g.reshape(nnz, 2) * torch.tensor([width / 2.0, height / 2.0], device=g.device)).norm(dim=-1)
            ids, gn, r = ids[visible], gn[visible], radii[visible].max(-1).values
            self.grad_sum.index_add_(0, ids, gn.to(self.grad_sum.dtype))
            self.count.index_add_(0, ids, torch.ones_like(gn, dtype=self.count.dtype))
            self.max_radius.scatter_reduce_(0, ids, r.to(self.max_radius.dtype), reduce="amax")
            return
        if g.numel() != 2 * n or out["radii"].numel() not in (n, 2 * n):
            raise ValueError(f"means2d.grad {tuple(g.shape)} / radii {tuple(out['radii'].shape)} do not cover "
                             f"the {n} Gaussians the statistics track (packed output needs gaussian_ids)")
        g = g.reshape(n, 2)  # gsplat unpacked: [1, N, 2] (one camera)
        radii = out["radii"].reshape(n, -1).float()
        # per-column ops instead of .all(-1) / .max(-1) over the short last axis (same values, several
        # times faster on CPU)
        r0, r1 = radii.unbind(-1) if radii.shape[1] == 2 else (radii[:, 0], radii[:, 0])
        visible = (r0 > 0) & (r1 > 0)
        gn = (g * torch.tensor([width / 2.0, height / 2.0], device=g.device)).norm(dim=-1)
        self.grad_sum += torch.where(visible, gn, torch.zeros_like(gn))
        self.count += visible.float()
        self.max_radius = torch.maximum(self.max_radius, torch.maximum(r0, r1))

    def step(self, model: GaussianModel, opt, it: int, gen: torch.Generator) -> None:
        """Hook after the optimizer step of iteration ``it`` (1-based). As in 3DGS, densification,
        pruning and opacity resets all happen only while ``it < densify_until``: a reset at
        ``densify_until`` itself would leave the Gaussians it dims unpruned for the rest of training."""
        cfg = self.cfg
        if it >= cfg.densify_until:
            return
        if it > cfg.densify_from and it % cfg.densify_interval == 0:
            self._densify_and_prune(model, opt, it, gen)
        if it % cfg.opacity_reset_interval == 0:
            with torch.no_grad():
                capped = torch.logit(torch.clamp_max(model.opacities, 0.01))
            _replace_one(model, opt, "opacity_logits", capped)

    def _densify_and_prune(self, model: GaussianModel, opt, it: int, gen: torch.Generator) -> None:
        cfg = self.cfg
        n = model.num_gaussians
        with torch.no_grad():
            avg = self.grad_sum / self.count.clamp_min(1)
            max_scale = model.scales.max(-1).values
            cand = avg >= cfg.densify_grad_threshold
            room = max(cfg.max_gaussians - n, 0)
            if int(cand.sum()) > room:  # keep the strongest gradients within the cap
                keep_idx = torch.argsort(avg, descending=True, stable=True)[:room]
                cand = torch.zeros_like(cand)
                cand[keep_idx] = True
            big = max_scale > cfg.percent_dense * self.extent
            clone, split = cand & ~big, cand & big
            # split: two samples from the Gaussian itself, scales / 1.6 (3DGS); the original goes
            idx_s = torch.nonzero(split).squeeze(1)
            rot = quat_to_rotmat(model.quats[idx_s])
            offs = torch.randn(2, idx_s.numel(), 3, generator=gen).to(model.means.device) * model.scales[idx_s]
            new_means = (model.means[idx_s][None] + (rot[None] @ offs[..., None]).squeeze(-1)).reshape(-1, 3)
            idx_c = torch.nonzero(clone).squeeze(1)
            src = torch.cat([idx_c, idx_s, idx_s])
            added = {name: p.detach()[src].clone() for name, p in model.named_parameters()}
            added["means"] = torch.cat([model.means.detach()[idx_c], new_means])
            added["log_scales"][idx_c.numel():] -= math.log(1.6)
            prune = model.opacities < cfg.prune_opacity
            if it > cfg.opacity_reset_interval:
                prune |= max_scale > cfg.prune_scale * self.extent
                if cfg.prune_screen_px > 0:
                    prune |= self.max_radius > cfg.prune_screen_px
            keep = torch.cat([~(prune | split), torch.ones(src.numel(), dtype=torch.bool, device=src.device)])
        def edit(name, t, is_moment):
            extra = torch.zeros_like(added[name]) if is_moment else added[name]
            return torch.cat([t, extra])[keep]

        _replace(model, opt, edit)
        self._reset_stats(model.num_gaussians)


def _replace_one(model: GaussianModel, opt, name: str, value: torch.Tensor) -> None:
    """Set one parameter to ``value`` (same shape) and zero its Adam moments."""
    def edit(n, t, is_moment):
        if n != name:
            return t
        return torch.zeros_like(t) if is_moment else value.detach().clone()

    _replace(model, opt, edit)


# ---------------------------------------------------------------------------------------- evaluation
def evaluate(model: GaussianModel, views) -> np.ndarray:
    """Per-view PSNR [N] (dB, eq. 9, over the whole image) of the model against ``views``; eclipse
    views are rendered with no Sun."""
    out = np.empty(len(views))
    with torch.no_grad():
        for i in range(len(views)):
            sun = np.zeros(3) if views.eclipse[i] else views.sun_dirs[i]
            r = model.render(views.viewmats[i], views.Ks[i], views.width, views.height, sun, depth=False)
            out[i] = psnr(r["rgb"].clamp(0, 1).cpu().numpy(), views.images[i])
    return out


# ---------------------------------------------------------------------------------------- training
def _zero_acc() -> dict:
    """The running sums of a curve row (loss, L1, train PSNR over ``k`` iterations), empty."""
    return {"loss": 0.0, "l1": 0.0, "psnr": 0.0, "k": 0}


@dataclass(eq=False)
class TrainingState:
    """Everything a training run carries from one iteration to the next, and what a checkpoint
    (:data:`CHECKPOINT_FILE`) holds of it: the model's parameters, the Adam state, the densifier's
    statistics, the last finished ``iteration``, the active SH degree, the remaining image
    ``order`` of the current pass, the numpy (image order) and torch (splits) generator states, the
    curve ``rows`` so far, the running sums ``acc`` of the next row and the elapsed time.
    ``cfg`` and ``extent`` are the run's constants (the checkpoint's digest covers them)."""

    cfg: GSConfig
    extent: float
    model: GaussianModel
    opt: FusedAdam
    densifier: Densifier
    rng: np.random.Generator
    gen: torch.Generator
    iteration: int = 0
    order: list = field(default_factory=list)
    rows: list = field(default_factory=list)
    acc: dict = field(default_factory=_zero_acc)
    t0: float = field(default_factory=time.perf_counter)  # perf_counter() at 0 s of training

    @classmethod
    def start(cls, init_views, cfg: GSConfig, seed: int, extra_points=None) -> "TrainingState":
        """Iteration 0 of a run: the generators seeded with ``seed``, the initial model from
        ``init_views`` and ``extra_points`` (:func:`initial_model`) with SH degree 0 on the training device, its
        optimizer and an empty densifier. The device is :func:`splatrl.gs.raster.resolve_device`
        of ``cfg.backend``, strict: "gsplat" raises RuntimeError without CUDA and gsplat."""
        rng = np.random.default_rng(int(seed))
        gen = torch.Generator().manual_seed(int(seed))
        model, extent = initial_model(init_views, cfg, rng, extra_points)
        device = raster.resolve_device(cfg.backend, strict=True, setting="gs.backend")
        model = model.to(device)
        model.active_sh_degree = 0
        opt = make_optimizer(model, cfg, extent)
        return cls(cfg, extent, model, opt, Densifier(cfg, extent, model.num_gaussians, device), rng, gen)

    @property
    def device(self) -> torch.device:
        """The training device."""
        return self.densifier.device

    def elapsed_s(self) -> float:
        """Seconds of training so far (resumed runs include the time before the checkpoint)."""
        return time.perf_counter() - self.t0

    def save(self, path: Path, digest: str) -> None:
        """Write the state to the checkpoint ``path`` atomically, tagged with the run's ``digest``."""
        save_checkpoint(path, {
            "digest": digest, "iteration": self.iteration, "active_sh_degree": self.model.active_sh_degree,
            "params": {n: p.detach().cpu().clone() for n, p in self.model.named_parameters()},
            "optimizer": self.opt.state_dict(),
            "densifier": self.densifier.state_dict(),
            "numpy_rng": self.rng.bit_generator.state, "torch_rng": self.gen.get_state(),
            "order": [int(j) for j in self.order], "rows": list(self.rows), "acc": dict(self.acc),
            "elapsed_s": self.elapsed_s(),
        })

    def load(self, path: Path, digest: str) -> bool:
        """Continue from the checkpoint at ``path`` if it belongs to this run (``digest``,
        :func:`splatrl.core.checkpoint.load_checkpoint`); False (state unchanged) otherwise.
        The parameters replace the model's (the number of Gaussians may differ from the initial
        model's after densification) and the optimizer is rebuilt around them."""
        doc = load_checkpoint(path, digest, "gs train")
        if doc is None:
            return False
        for name, _ in list(self.model.named_parameters()):
            setattr(self.model, name, torch.nn.Parameter(doc["params"][name].to(self.device)))
        self.model.active_sh_degree = doc["active_sh_degree"]
        self.opt = make_optimizer(self.model, self.cfg, self.extent)
        self.opt.load_state_dict(doc["optimizer"])
        self.densifier.load_state_dict(doc["densifier"])
        self.rng.bit_generator.state = doc["numpy_rng"]
        self.gen.set_state(doc["torch_rng"])
        self.order, self.rows, self.acc = list(doc["order"]), list(doc["rows"]), dict(doc["acc"])
        self.t0 -= doc["elapsed_s"]
        self.iteration = doc["iteration"]
        return True


def train(views, cfg, seed: int, eval_views=None, progress: bool = True, checkpoint_dir=None,
          checkpoint_interval: int | None = None, init_views=None, extra_points=None):
    """Fit a Gaussian model to ``views`` (a :class:`splatrl.render.dataset.Views`).

    Args:
        views: training images with poses and body-frame Sun directions (eclipse views, black, are
            skipped for the photometric loss but their depth maps still seed the initial points).
        cfg: :class:`GSConfig` or its dict.
        seed: seeds the initial points, the image order and the splits; on CPU the result is
            bit-for-bit reproducible for a given seed and thread count.
        eval_views: optional views for the curve's ``psnr_eval`` (mean per-view PSNR of the lit ones).
        progress: show a tqdm progress bar.
        checkpoint_dir: folder for the run's checkpoint (:data:`CHECKPOINT_FILE`), or None (no
            checkpoints). Every ``checkpoint_interval`` iterations the whole training state
            (:class:`TrainingState`) is written there atomically. When the folder holds a
            checkpoint of the same run (:func:`gs_checkpoint_digest`), training resumes after its iteration and, on CPU, ends with
            the same bytes as an uninterrupted run; a mismatching one is ignored with a note.
        checkpoint_interval: iterations between checkpoints (0: none); None: ``cfg.checkpoint_interval``.
        init_views: the views whose depth maps seed the initial points (``gs.init: depth``); None:
            ``views`` (e.g. a refinement whose captures carry no depth passes the coarse set).
        extra_points: (points [M,3], colours [M,3], unit directions towards their cameras [M,3])
            added to the depth-seeded initial points (a refinement's structure-from-motion points,
            :mod:`splatrl.gs.sfm`), or None.

    Returns:
        (model, curve) with curve a DataFrame of :data:`GS_CURVE_COLUMNS`, one row per ``log_interval``.

    Raises:
        FloatingPointError: if the loss becomes NaN or infinite (names the iteration).
        ValueError: if there is no lit training view.
    """
    from tqdm.auto import tqdm

    cfg = cfg if isinstance(cfg, GSConfig) else GSConfig.from_dict(cfg)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    lit = np.nonzero(~np.asarray(views.eclipse, dtype=bool))[0]
    if lit.size == 0:
        raise ValueError(f"train: none of the {len(views)} training views is lit (all in eclipse)")
    eval_lit = None
    if eval_views is not None:
        eval_lit = eval_views.subset(~np.asarray(eval_views.eclipse, dtype=bool))
    with raster.render_threads(cfg.threads):  # see GSConfig.threads
        state = TrainingState.start(views if init_views is None else init_views, cfg, seed, extra_points)
        images = torch.as_tensor(views.images)
        W, H = views.width, views.height
        interval = cfg.checkpoint_interval if checkpoint_interval is None else int(checkpoint_interval)
        ckpt_path = digest = None
        if checkpoint_dir is not None and interval > 0:
            ckpt_path = Path(checkpoint_dir) / CHECKPOINT_FILE
            Path(checkpoint_dir).mkdir(parents=True, exist_ok=True)
            digest = gs_checkpoint_digest(views, cfg, seed, eval_views, init_views, extra_points)
            if state.load(ckpt_path, digest):
                print(f"gs train: resumed from checkpoint {ckpt_path} at iteration {state.iteration} "
                      f"of {cfg.iterations} ({state.model.num_gaussians} Gaussians)", flush=True)
        model, opt, densifier, extent, gen = state.model, state.opt, state.densifier, state.extent, state.gen
        bar = tqdm(range(state.iteration + 1, cfg.iterations + 1), desc="gs train", disable=not progress,
                   mininterval=1.0, initial=state.iteration, total=cfg.iterations)
        for it in bar:
            if not state.order:
                state.order = list(state.rng.permutation(lit))
            i = int(state.order.pop())
            for group in opt.param_groups:
                if group["name"] == "means":
                    group["lr"] = means_lr(cfg, extent, it)
            if it % cfg.sh_degree_interval == 0:
                model.active_sh_degree = min(model.active_sh_degree + 1, model.sh_degree)
            out = model.render(views.viewmats[i], views.Ks[i], W, H, views.sun_dirs[i], depth=False)
            if out["means2d"] is not None:
                out["means2d"].retain_grad()
            target = images[i].to(state.device)
            loss, l1 = photometric_loss(out["rgb"], target, cfg.ssim_lambda)
            if not bool(torch.isfinite(loss)):
                raise FloatingPointError(
                    f"gs training diverged: loss is {float(loss.detach())} at iteration {it} (view {i}, "
                    f"{model.num_gaussians} Gaussians); lower the learning rates")
            loss.backward()
            if it < cfg.densify_until:  # the statistics feed densification steps only
                densifier.observe(out, W, H)
            opt.step()
            opt.zero_grad(set_to_none=True)
            densifier.step(model, opt, it, gen)
            with torch.no_grad():
                mse = float(((out["rgb"].detach().clamp(0, 1) - target) ** 2).mean())
            acc = state.acc
            acc["loss"] += float(loss.detach())
            acc["l1"] += float(l1.detach())
            acc["psnr"] += psnr_from_mse(mse, scalar=True)
            acc["k"] += 1
            last = it == cfg.iterations
            if it % cfg.log_interval == 0 or last:
                do_eval = eval_lit is not None and len(eval_lit) > 0 and (
                    last or (cfg.eval_interval > 0 and it % cfg.eval_interval == 0))
                k = acc["k"]
                state.rows.append({
                    "iteration": it, "loss": acc["loss"] / k, "l1": acc["l1"] / k, "psnr_train": acc["psnr"] / k,
                    "psnr_eval": float(evaluate(model, eval_lit).mean()) if do_eval else float("nan"),
                    "n_gaussians": model.num_gaussians, "elapsed_s": state.elapsed_s(),
                })
                state.acc = _zero_acc()
                bar.set_postfix(n=model.num_gaussians, psnr=f"{state.rows[-1]['psnr_train']:.1f}")
            state.iteration = it
            if ckpt_path is not None and it % interval == 0:
                state.save(ckpt_path, digest)
        bar.close()
    return model, pd.DataFrame(state.rows, columns=list(GS_CURVE_COLUMNS))


# ---------------------------------------------------------------------------------------- checkpoints
CHECKPOINT_FILE = "gs_checkpoint.pt"  # the one (latest) checkpoint of a training run in its folder


def _views_digest(h, views) -> None:
    """Feed the arrays that training reads from ``views`` into the hash ``h``."""
    for a in (views.images, views.depths, views.viewmats, views.Ks, views.sun_dirs, views.eclipse):
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())


def gs_checkpoint_digest(views, cfg: GSConfig, seed: int, eval_views=None, init_views=None, extra_points=None) -> str:
    """SHA-256 of what determines a training run: the config (without ``checkpoint_interval``,
    which does not change the result), the seed, the training views, the evaluation views, the
    initialisation views when they are not the training views and the extra initial points.
    A checkpoint is resumed only when its stored digest equals the run's."""
    h = hashlib.sha256()
    doc = {k: v for k, v in cfg.to_dict().items() if k != "checkpoint_interval"}
    h.update(json.dumps({"cfg": doc, "seed": int(seed)}, sort_keys=True, default=str).encode())
    _views_digest(h, views)
    if eval_views is not None:
        h.update(b"eval")
        _views_digest(h, eval_views)
    if init_views is not None:
        h.update(b"init")
        _views_digest(h, init_views)
    if extra_points is not None:
        h.update(b"extra")
        for a in extra_points:
            h.update(np.ascontiguousarray(a, dtype=np.float32).tobytes())
    return h.hexdigest()


__all__ = ["train", "TrainingState", "evaluate", "FusedAdam", "CHECKPOINT_FILE", "gs_checkpoint_digest", "ssim", "photometric_loss", "photometric_loss_reference", "backproject_depths", "initial_model", "Densifier",
           "make_optimizer", "means_lr", "GS_CURVE_COLUMNS", "SH_C0"]
