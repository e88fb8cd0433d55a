"""The Gaussian model: geometry, Sun-conditioned appearance, rendering, .pt and 3DGS-PLY files.

Appearance ("sun" mode, the default). The ground truth is lit by one directional Sun and nothing
else (space imagery: Lambert + Blinn-Phong, hard cast shadows, black in eclipse), and one model
must reproduce all 24 Sun contexts. Each Gaussian therefore carries the terms of that image
formation instead of a baked colour (after Park & D'Amico 2025 and AstroSplat, which feed the Sun
direction and per-Gaussian reflectance into GS):

    c = v(s) · (albedo · max(0, n·s) + k_s · max(0, n·h)^p) + Σ_{l>=1} SH_l(view) · f_rest

with s the body-frame Sun direction, n the Gaussian's learned normal turned towards the camera
(thin panels are seen from both sides, as the ground-truth renderer shades them), h the half
vector of s and the view direction, and v(s) = sigmoid(Σ_k w_k Y_k(s)) a learned per-Gaussian
Sun visibility over the Sun direction (real SH of degree ``sun_vis_degree``): it is what lets a
Gaussian go dark when another part of the spacecraft shadows it for some Sun directions only. The
view-dependent SH residual (zero at start, degree schedule as in 3DGS) absorbs what the rest
misses. A zero ``sun_dir`` means eclipse: everything is black, as in the ground truth.
"sh" mode is plain 3DGS (colour = SH(view) + 0.5, Sun ignored), kept for comparison.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import torch

from splatrl.core.sh import n_basis, real_sh_basis
from splatrl.gs import native
from splatrl.gs.raster import check_backend, rasterize, resolve_backend, resolve_device

MODEL_FILE = "model.pt"  # file name of a saved model in a GS stage folder

SH_C0 = 0.28209479177387814  # Y_00; 3DGS stores colour = SH_C0 * f_dc + 0.5
PARAM_NAMES = {
    "sh": ("means", "log_scales", "quats", "opacity_logits", "sh_dc", "sh_rest"),
    "sun": ("means", "log_scales", "quats", "opacity_logits", "albedo_logits", "sh_rest", "normals",
            "sun_vis", "specular_logits"),
}


def _sh_signs(degree: int) -> torch.Tensor:
    """(-1)^m per basis function: turns ``real_sh_basis`` into the 3DGS/gsplat SH convention (whose
    degree-1 row is -C1·y, C1·z, -C1·x), so the PLY's f_rest are what standard viewers expect."""
    return torch.tensor([(-1.0) ** abs(m) for l in range(degree + 1) for m in range(-l, l + 1)])


def view_sh_basis(dirs: torch.Tensor, degree: int) -> torch.Tensor:
    """3DGS-convention real SH [N,(degree+1)²] at unit view directions dirs [N,3] (Gaussian→camera)."""
    return real_sh_basis(dirs, degree) * _sh_signs(degree).to(dirs)


_SUN_BASIS: dict = {}  # (Sun direction bytes, degree) -> real SH basis [(L+1)²]; a dataset has few Sun contexts


def _sun_basis(sun_dir: torch.Tensor, degree: int) -> torch.Tensor:
    """``real_sh_basis(sun_dir, degree)`` of one direction [3], remembered per direction (the SH
    recurrence is a few hundred µs of small torch ops; training cycles through a few Sun contexts)."""
    s = sun_dir.detach().float().cpu().contiguous()
    key = (s.numpy().tobytes(), int(degree))
    basis = _SUN_BASIS.get(key)
    if basis is None:
        if len(_SUN_BASIS) >= 4096:
            _SUN_BASIS.clear()
        basis = _SUN_BASIS[key] = real_sh_basis(s[None, :], int(degree))[0]
    return basis


def _as_float_tensor(v, shape: tuple, name: str) -> torch.Tensor:
    t = v.detach().to(torch.float32) if isinstance(v, torch.Tensor) else torch.as_tensor(np.asarray(v, dtype=np.float32))
    if tuple(t.shape) != shape:
        raise ValueError(f"{name} must have shape {shape}, got {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name} contains non-finite values: {t.tolist()}")
    return t


def _sun_inputs(means, normals, albedo_logits, specular_logits, sun_vis, sh_rest, cam_center, sun_dir, vis_basis,
                deg: int) -> tuple[torch.Tensor, ...]:
    """The inputs of csrc/appearance.c's "sun" colours as its entry points take them (detached,
    contiguous float32): means, normals, albedo_logits, specular_logits, sun_vis, vis_basis,
    sh_rest, cam_center, sun_dir; ValueError for an active SH degree ``deg`` they cannot hold."""
    if not 0 <= deg <= 3 or (deg + 1) ** 2 - 1 > sh_rest.shape[1]:
        raise ValueError(f"active SH degree {deg} needs 0..3 and {(deg + 1) ** 2 - 1} sh_rest rows")
    return tuple(t.detach().float().contiguous()
                 for t in (means, normals, albedo_logits, specular_logits, sun_vis, vis_basis, sh_rest, cam_center,
                           sun_dir))  # fmt: skip


SUN_COLOR_PARAMS = ("means", "normals", "albedo_logits", "specular_logits", "sun_vis", "sh_rest")
"""The parameters of the "sun" colours, in the order of the C kernels' gradients and Fisher columns."""


class _SunColorsCPU(torch.autograd.Function):
    """The "sun" colours [N,3] of :meth:`GaussianModel.colors_reference` by the C library
    (csrc/appearance.c), differentiable w.r.t. means, normals, albedo_logits, specular_logits,
    sun_vis and sh_rest. ``vis_basis`` [(Lv+1)²] is the real SH basis at the unit Sun direction,
    ``deg`` the active view-SH degree (0..3)."""

    @staticmethod
    def forward(ctx, means, normals, albedo_logits, specular_logits, sun_vis, sh_rest, cam_center, sun_dir,
                vis_basis, deg, exponent):
        lib = native.lib()
        m, nrm, alb, spec, vis, vb, rest, cam, sun = _sun_inputs(means, normals, albedo_logits, specular_logits,
                                                                 sun_vis, sh_rest, cam_center, sun_dir, vis_basis, deg)
        n = m.shape[0]
        colors = torch.empty(n, 3)
        state = torch.empty(n, lib.gs_sun_state_floats())  # per-Gaussian values the backward reuses
        lib.gs_sun_colors_forward(n, m.data_ptr(), nrm.data_ptr(), alb.data_ptr(), spec.data_ptr(), vis.data_ptr(),
                                  vis.shape[1], vb.data_ptr(), rest.data_ptr(), rest.shape[1], int(deg),
                                  cam.data_ptr(), sun.data_ptr(), float(exponent), colors.data_ptr(),
                                  state.data_ptr(), native.threads())
        ctx.save_for_backward(vb, rest, sun, state)
        ctx.deg, ctx.exponent, ctx.n_vis = int(deg), float(exponent), vis.shape[1]
        return colors

    @staticmethod
    def backward(ctx, g_colors):
        vb, rest, sun, state = ctx.saved_tensors
        n = rest.shape[0]
        grads = [torch.empty(n, 3), torch.empty(n, 3), torch.empty(n, 3), torch.empty(n), torch.empty(n, ctx.n_vis),
                 torch.empty_like(rest)]
        gc = g_colors.float().contiguous()
        native.lib().gs_sun_colors_backward(n, ctx.n_vis, vb.data_ptr(), rest.data_ptr(), rest.shape[1], ctx.deg,
                                             sun.data_ptr(), ctx.exponent, state.data_ptr(), gc.data_ptr(),
                                             *(g.data_ptr() for g in grads), native.threads())
        # At degree 0 the reference never touches sh_rest: no gradient at all (not zeros), so that
        # Adam skips it as it does there instead of decaying its moments.
        return (*grads[:5], grads[5] if ctx.deg > 0 else None, None, None, None, None, None)


class GaussianModel(torch.nn.Module):
    """N anisotropic 3D Gaussians with a Sun-conditioned ("sun") or static-SH ("sh") colour.

    Parameters (torch.nn.Parameter, body frame, metres):
        means [N,3]; log_scales [N,3] (log of the linear scales); quats [N,4] (w,x,y,z, unnormalised);
        opacity_logits [N]; sh_rest [N,(L+1)²-1,3] (view-dependent SH, l >= 1, 3DGS convention);
        "sh": sh_dc [N,3]; "sun": albedo_logits [N,3], normals [N,3] (unnormalised),
        sun_vis [N,(Lv+1)²] (Sun-visibility SH coefficients), specular_logits [N].

    Args:
        params: mapping name → tensor (see above); the names must match ``appearance``.
        appearance: "sun" or "sh".
        sh_degree: maximum view-dependent SH degree L (0..3).
        sun_vis_degree: degree Lv of the Sun-visibility function ("sun").
        specular_exponent: Blinn-Phong exponent ("sun").
        backend: the rasterizer backend preference (one of :data:`splatrl.gs.raster.BACKENDS`),
            saved with the model; each render resolves it for the parameters' device at run time
            (:func:`splatrl.gs.raster.resolve_backend`, :attr:`render_backend`), so a model trained
            with "gsplat" renders with the C backend on a CPU machine and with gsplat on CUDA.
    """

    def __init__(self, params: dict, appearance: str = "sun", sh_degree: int = 3, sun_vis_degree: int = 2,
                 specular_exponent: float = 32.0, backend: str = "auto"):
        super().__init__()
        if appearance not in PARAM_NAMES:
            raise ValueError(f"appearance must be one of {tuple(PARAM_NAMES)}, got {appearance!r}")
        missing = sorted(set(PARAM_NAMES[appearance]) - set(params))
        extra = sorted(set(params) - set(PARAM_NAMES[appearance]))
        if missing or extra:
            raise ValueError(f"parameters for appearance {appearance!r}: missing {missing}, unexpected {extra}")
        check_backend(backend)
        self.appearance = appearance
        self.sh_degree = int(sh_degree)
        self.sun_vis_degree = int(sun_vis_degree)
        self.specular_exponent = float(specular_exponent)
        self.backend = backend
        self.active_sh_degree = self.sh_degree
        for name in PARAM_NAMES[appearance]:
            self.register_parameter(name, torch.nn.Parameter(torch.as_tensor(params[name], dtype=torch.float32).clone()))
        n = self.means.shape[0]
        expect = {"sh_rest": (n, n_basis(self.sh_degree) - 1, 3), "sun_vis": (n, n_basis(self.sun_vis_degree))}
        for name, shape in expect.items():
            if name in params and tuple(getattr(self, name).shape) != shape:
                raise ValueError(f"{name} must have shape {shape}, got {tuple(getattr(self, name).shape)}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_points(cls, points, colors, normals=None, scales=None, opacity: float = 0.1, appearance: str = "sun",
                    sh_degree: int = 3, sun_vis_degree: int = 2, specular_exponent: float = 32.0,
                    backend: str = "auto") -> "GaussianModel":
        """Isotropic Gaussians at ``points`` [N,3] (m) with base colours ``colors`` [N,3] in [0,1].

        ``normals`` [N,3] initialise the "sun" normals (default: radially outward); ``scales`` [N]
        (m) default to the mean distance to the 3 nearest neighbours, as in 3DGS.
        """
        pts = torch.as_tensor(np.asarray(points, dtype=np.float32))
        if pts.dim() != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
            raise ValueError(f"points must have shape [N>=1, 3], got {tuple(pts.shape)}")
        n = pts.shape[0]
        col = torch.as_tensor(np.asarray(colors, dtype=np.float32)).clamp(0.02, 0.98)
        if tuple(col.shape) != (n, 3):
            raise ValueError(f"colors must have shape {(n, 3)}, got {tuple(col.shape)}")
        if scales is None:
            scales = knn_scale(pts.numpy())
        sc = torch.as_tensor(np.asarray(scales, dtype=np.float32)).reshape(n).clamp_min(1e-6)
        if not 0 < opacity < 1:
            raise ValueError(f"opacity must be in (0, 1), got {opacity!r}")
        params = {
            "means": pts,
            "log_scales": torch.log(sc)[:, None].repeat(1, 3),
            "quats": torch.tensor([1.0, 0.0, 0.0, 0.0]).repeat(n, 1),
            "opacity_logits": torch.full((n,), float(np.log(opacity / (1 - opacity)))),
            "sh_rest": torch.zeros(n, n_basis(sh_degree) - 1, 3),
        }
        if appearance == "sh":
            params["sh_dc"] = (col - 0.5) / SH_C0
        else:
            nrm = pts if normals is None else torch.as_tensor(np.asarray(normals, dtype=np.float32))
            nrm = nrm / nrm.norm(dim=1, keepdim=True).clamp_min(1e-9)
            vis = torch.zeros(n, n_basis(sun_vis_degree))
            vis[:, 0] = 2.0 / 0.28209479177387814  # sigmoid(2) = 0.88: start mostly lit
            params.update(albedo_logits=torch.logit(col), normals=nrm, sun_vis=vis,
                          specular_logits=torch.full((n,), -3.0))
        return cls(params, appearance, sh_degree, sun_vis_degree, specular_exponent, backend)

    # ------------------------------------------------------------------ activations
    @property
    def num_gaussians(self) -> int:
        return int(self.means.shape[0])

    @property
    def scales(self) -> torch.Tensor:
        return torch.exp(self.log_scales)

    @property
    def opacities(self) -> torch.Tensor:
        return torch.sigmoid(self.opacity_logits)

    @property
    def render_backend(self) -> str:
        """The backend that renders this model where its parameters are now: ``backend``
        resolved for their device (:func:`splatrl.gs.raster.resolve_backend`)."""
        return resolve_backend(self.backend, self.means.device)

    def colors(self, cam_center: torch.Tensor, sun_dir: torch.Tensor) -> torch.Tensor:
        """Per-Gaussian RGB [N,3] for a camera at ``cam_center`` [3] (m) and body-frame ``sun_dir`` [3]
        (unit; zero = eclipse).

        "sun" colours of CPU tensors come from one fused C kernel, forward and backward
        (csrc/appearance.c: the autograd graph of the ~40 small torch ops cost more than the
        rasterizer) when :attr:`render_backend` is "cpu"; :meth:`colors_reference` is the PyTorch
        version it is tested against, and what "sh" mode, the "torch" backend and CUDA use."""
        if self.appearance == "sun" and not self.means.is_cuda and self.render_backend == "cpu":
            if float(sun_dir.norm()) == 0.0:  # eclipse: no light at all
                return torch.zeros_like(self.means)
            vis_basis = _sun_basis(sun_dir, self.sun_vis_degree)
            return _SunColorsCPU.apply(self.means, self.normals, self.albedo_logits, self.specular_logits,
                                       self.sun_vis, self.sh_rest, cam_center, sun_dir, vis_basis,
                                       self.active_sh_degree, self.specular_exponent)
        return self.colors_reference(cam_center, sun_dir)

    def sun_colors_fisher(self, cam_center: torch.Tensor, sun_dir: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """What FisherRF's diagonal (:mod:`splatrl.reward.fisher`) needs of the "sun" colours'
        Jacobian, by one C pass (csrc/appearance.c, gs_sun_colors_fisher; no autograd: three
        backward passes per (view, Sun) pair cost several times as much): (colours [N,3] of
        :meth:`colors` on the C backend, sq [N, Pc] = Σ_ch (∂col_ch/∂θ)² over the flattened columns
        of :data:`SUN_COLOR_PARAMS` in that order, ∂col_ch/∂mean_j [N,3,3]); each channel's
        gradients are those of the autograd backward bit for bit. Eclipse (zero ``sun_dir``): zeros."""
        if self.appearance != "sun" or self.means.is_cuda or self.render_backend != "cpu":
            raise ValueError("sun_colors_fisher needs a 'sun' model on the CPU with the C backend")
        n = self.num_gaussians
        n_cols = sum(int(np.prod(getattr(self, name).shape[1:], dtype=np.int64)) for name in SUN_COLOR_PARAMS)
        if float(sun_dir.norm()) == 0.0:  # eclipse: no light at all
            return torch.zeros(n, 3), torch.zeros(n, n_cols), torch.zeros(n, 3, 3)
        m, nrm, alb, spec, vis, vb, rest, cam, sun = _sun_inputs(
            *(getattr(self, name) for name in SUN_COLOR_PARAMS), cam_center, sun_dir,
            _sun_basis(sun_dir, self.sun_vis_degree), self.active_sh_degree)  # fmt: skip
        colors, sq, jac_means = torch.empty(n, 3), torch.empty(n, n_cols), torch.empty(n, 3, 3)
        native.lib().gs_sun_colors_fisher(n, m.data_ptr(), nrm.data_ptr(), alb.data_ptr(), spec.data_ptr(),
                                          vis.data_ptr(), vis.shape[1], vb.data_ptr(), rest.data_ptr(),
                                          rest.shape[1], self.active_sh_degree, cam.data_ptr(), sun.data_ptr(),
                                          self.specular_exponent, colors.data_ptr(), sq.data_ptr(),
                                          jac_means.data_ptr(), native.threads())  # fmt: skip
        return colors, sq, jac_means

    def colors_reference(self, cam_center: torch.Tensor, sun_dir: torch.Tensor) -> torch.Tensor:
        """:meth:`colors` by PyTorch ops and autograd (the obviously-correct form)."""
        view = cam_center[None, :] - self.means
        view = view / view.norm(dim=1, keepdim=True).clamp_min(1e-9)
        deg = self.active_sh_degree
        residual = 0.0
        if deg > 0:
            basis = view_sh_basis(view, deg)[:, 1:]  # [N,(deg+1)²-1]
            residual = (basis[:, :, None] * self.sh_rest[:, : basis.shape[1]]).sum(1)
        if self.appearance == "sh":
            return torch.clamp_min(SH_C0 * self.sh_dc + 0.5 + residual, 0.0)
        if float(sun_dir.norm()) == 0.0:  # eclipse: no light at all
            return torch.zeros_like(self.means)
        n = self.normals / self.normals.norm(dim=1, keepdim=True).clamp_min(1e-9)
        n = torch.where(((n * view).sum(1, keepdim=True) < 0), -n, n)  # face the camera
        s = sun_dir[None, :]
        ndl = torch.clamp_min((n * s).sum(1), 0.0)
        h = s + view
        h = h / h.norm(dim=1, keepdim=True).clamp_min(1e-9)
        spec = torch.sigmoid(self.specular_logits) * torch.clamp_min((n * h).sum(1), 0.0) ** self.specular_exponent
        vis = torch.sigmoid((real_sh_basis(sun_dir[None, :], self.sun_vis_degree) * self.sun_vis).sum(1))
        lit = vis[:, None] * (torch.sigmoid(self.albedo_logits) * ndl[:, None] + spec[:, None])
        return torch.clamp_min(lit + residual, 0.0)

    # ------------------------------------------------------------------ rendering
    def camera_tensors(self, viewmat, K) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(viewmat [4,4], K [3,3], camera centre [3]) as float32 tensors on the parameters' device,
        as :meth:`render` takes a camera (numpy or torch; checked for shape and finite values)."""
        dev = self.means.device
        vm = _as_float_tensor(viewmat, (4, 4), "viewmat").to(dev)
        Kt = _as_float_tensor(K, (3, 3), "K").to(dev)
        R, t = vm[:3, :3], vm[:3, 3]
        return vm, Kt, -R.T @ t

    def sun_vis_basis(self, sun_dir: torch.Tensor) -> torch.Tensor:
        """The real SH basis [(Lv+1)²] of the Sun-visibility function at the unit Sun direction
        ``sun_dir`` [3] (remembered per direction)."""
        return _sun_basis(sun_dir, self.sun_vis_degree)

    def sun_tensor(self, sun_dir) -> torch.Tensor:
        """The Sun direction [3] as :meth:`render` uses it: float32 on the parameters' device, unit
        length (a zero vector, eclipse, stays zero)."""
        s = _as_float_tensor(sun_dir, (3,), "sun_dir").to(self.means.device)
        ns = float(s.norm())
        return s / ns if ns > 0 else s

    def render(self, viewmat, K, width: int, height: int, sun_dir, background=None, depth: bool = True) -> dict:
        """Render one view. ``viewmat`` [4,4] world→camera (OpenCV), ``K`` [3,3], ``sun_dir`` [3]
        body-frame unit Sun direction (zero vector: eclipse), numpy or torch.

        Returns dict rgb [H,W,3], alpha [H,W,1], depth [H,W,1] (expected camera-z depth, m; None with
        ``depth=False``, which training uses: :func:`splatrl.gs.raster.rasterize`) as torch tensors
        (differentiable), plus means2d / radii for the trainer's densification statistics.
        """
        vm, Kt, cam_center = self.camera_tensors(viewmat, K)
        colors = self.colors(cam_center, self.sun_tensor(sun_dir))
        return rasterize(self.means, self.quats, self.scales, self.opacities, colors, vm, Kt, width, height,
                         background=background, backend=self.render_backend, depth=depth)

    # ------------------------------------------------------------------ files
    def _meta(self) -> dict:
        return {"appearance": self.appearance, "sh_degree": self.sh_degree, "sun_vis_degree": self.sun_vis_degree,
                "specular_exponent": self.specular_exponent, "backend": self.backend}

    def save(self, path) -> None:
        """Write the model to a ``.pt`` file (parameters and settings; no optimizer state)."""
        torch.save({"format": "splatrl.gs.GaussianModel/1", "meta": self._meta(),
                    "params": {k: v.detach().cpu() for k, v in self.named_parameters()}}, Path(path))

    @classmethod
    def load(cls, path, backend: str | None = None, device="cpu") -> "GaussianModel":
        """Read a model written by :meth:`save` onto ``device`` ("auto": the device its backend
        runs on, :func:`splatrl.gs.raster.resolve_device`; default CPU). The stored backend (the
        one it was trained with) is kept as the preference, resolved at each render for the device
        (:attr:`render_backend`); ``backend`` overrides it."""
        from splatrl.core.stagefiles import stage_file_error

        path = Path(path)
        expected = "a splatrl GaussianModel file (GaussianModel.save)"
        try:
            doc = torch.load(path, map_location="cpu", weights_only=True)
        except (OSError, RuntimeError, EOFError, ValueError, pickle.UnpicklingError) as e:  # truncated: miniz errors
            raise stage_file_error(path, expected, e) from e
        if not isinstance(doc, dict) or doc.get("format") != "splatrl.gs.GaussianModel/1":
            raise stage_file_error(path, expected, "no GaussianModel format tag")
        meta = dict(doc["meta"])
        if backend is not None:
            meta["backend"] = backend
        try:
            model = cls(doc["params"], **meta)
        except (KeyError, TypeError, ValueError) as e:  # mis-shaped parameters
            raise stage_file_error(path, expected, e) from e
        dev = resolve_device(model.backend) if device == "auto" else torch.device(device)
        return model if dev.type == "cpu" else model.to(dev)

    def save_ply(self, path) -> None:
        """Write a standard 3DGS PLY: x,y,z, nx,ny,nz, f_dc_0..2, f_rest_0.., opacity (logit),
        scale_0..2 (log), rot_0..3 (w,x,y,z). In "sun" mode f_dc holds the albedo lit head-on
        (so viewers show the base colour), nx,ny,nz the learned normals, and the Sun terms follow
        as extra properties (sun_vis_*, specular) that standard viewers ignore."""
        from plyfile import PlyData, PlyElement

        with torch.no_grad():
            n = self.num_gaussians
            if self.appearance == "sh":
                f_dc, normals = self.sh_dc, torch.zeros(n, 3)
            else:
                f_dc = (torch.sigmoid(self.albedo_logits) - 0.5) / SH_C0
                normals = self.normals / self.normals.norm(dim=1, keepdim=True).clamp_min(1e-9)
            # 3DGS stores f_rest channel-major: f_rest_{c*(K-1)+k}
            f_rest = self.sh_rest.transpose(1, 2).reshape(n, -1)
            cols = [("x", self.means[:, 0]), ("y", self.means[:, 1]), ("z", self.means[:, 2]),
                    ("nx", normals[:, 0]), ("ny", normals[:, 1]), ("nz", normals[:, 2])]
            cols += [(f"f_dc_{i}", f_dc[:, i]) for i in range(3)]
            cols += [(f"f_rest_{i}", f_rest[:, i]) for i in range(f_rest.shape[1])]
            cols += [("opacity", self.opacity_logits)]
            cols += [(f"scale_{i}", self.log_scales[:, i]) for i in range(3)]
            cols += [(f"rot_{i}", self.quats[:, i]) for i in range(4)]
            if self.appearance == "sun":
                cols += [(f"sun_vis_{i}", self.sun_vis[:, i]) for i in range(self.sun_vis.shape[1])]
                cols += [("specular", self.specular_logits)]
            data = np.empty(n, dtype=[(name, "f4") for name, _ in cols])
            for name, v in cols:
                data[name] = v.detach().cpu().numpy()
        PlyData([PlyElement.describe(data, "vertex")]).write(str(Path(path)))


def knn_scale(points: np.ndarray, k: int = 3) -> np.ndarray:
    """Mean distance [N] (m) from each point [N,3] to its k nearest neighbours (3DGS's initial scale)."""
    from scipy.spatial import cKDTree

    n = points.shape[0]
    if n < 2:
        return np.full(n, 0.01, dtype=np.float32)
    kk = min(k, n - 1)
    d, _ = cKDTree(points).query(points, k=kk + 1)
    return np.maximum(d[:, 1:].mean(axis=1), 1e-6).astype(np.float32)
