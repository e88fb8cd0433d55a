"""Differentiable Gaussian rasterization: EWA projection + alpha compositing, three backends.

``rasterize`` is the one entry point. The projection of 3D Gaussians to screen-space ellipses and the
compositing of the depth-sorted ellipses have three interchangeable backends:

- ``"cpu"``: the compiled C library (:mod:`splatrl.gs.native`, csrc/raster.c): EWA projection,
  16x16 tile binning and compositing, each with a hand-written backward, parallel on the library's
  own threads (:func:`set_num_threads`, by default ``torch.get_num_threads()``).
- ``"torch"``: a pure-PyTorch reference (:func:`project` with autograd, dense compositing per tile),
  which the tests compare ``cpu`` against.
- ``"gsplat"``: gsplat's CUDA rasterizer (CUDA tensors, gsplat installed).

``"auto"`` picks by the tensors' device at run time (:func:`resolve_backend`): gsplat for CUDA
tensors when gsplat is installed, else the torch backend on CUDA; the C backend on CPU.

Conventions (docs/conventions.md): OpenCV camera, world→camera ``viewmat``; pixel centres at integer + 0.5;
quats (w, x, y, z); linear scales; EWA projection with a 0.3 px² low-pass; alpha =
min(0.999, o·exp(-power)); contributions with alpha < 1/255 skipped; a pixel stops before the
Gaussian that would take its transmittance below 1e-4.
"""

from __future__ import annotations

import numpy as np
import torch

from splatrl.gs import native
from splatrl.gs.native import num_threads, render_threads, set_num_threads  # re-exported: raster's thread API

TILE = 16
NEAR_PLANE = 0.01  # [m] Gaussians closer to (or behind) the camera are culled
EPS2D = 0.3  # [px²] screen-space low-pass added to every projected covariance
ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.999
T_MIN = 1e-4
MAX_CHANNELS = 15  # the C library blends at most 16 channels, one of which carries depth
BACKENDS = ("auto", "cpu", "torch", "gsplat")

def _rotation_basis() -> torch.Tensor:
    """[16, 9]: maps the outer product q qᵀ (flattened, index 4a+b over w,x,y,z) of a unit
    quaternion to R - I (flattened row-major), R the rotation matrix."""
    w, x, y, z = range(4)
    terms = {  # entry (row, col) of R - I: list of (coefficient, a, b) for q_a q_b
        (0, 0): [(-2, y, y), (-2, z, z)], (0, 1): [(2, x, y), (-2, w, z)], (0, 2): [(2, x, z), (2, w, y)],
        (1, 0): [(2, x, y), (2, w, z)], (1, 1): [(-2, x, x), (-2, z, z)], (1, 2): [(2, y, z), (-2, w, x)],
        (2, 0): [(2, x, z), (-2, w, y)], (2, 1): [(2, y, z), (2, w, x)], (2, 2): [(-2, x, x), (-2, y, y)],
    }
    basis = torch.zeros(16, 9)
    for (r, c), lst in terms.items():
        for coef, i, j in lst:
            basis[4 * i + j, 3 * r + c] += coef
    return basis


_ROT_BASIS = _rotation_basis()


def quat_to_rotmat(quats: torch.Tensor) -> torch.Tensor:
    """Rotation matrices [N,3,3] of quaternions [N,4] (w, x, y, z; need not be unit length)."""
    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    qq = (q[:, :, None] * q[:, None, :]).reshape(-1, 16)
    eye = torch.eye(3, dtype=q.dtype, device=q.device).reshape(9)
    return (qq @ _ROT_BASIS.to(q) + eye).reshape(-1, 3, 3)


def project(means, quats, scales, opacities, viewmat, K, width: int, height: int) -> dict:
    """EWA projection of 3D Gaussians to screen-space ellipses (differentiable, PyTorch).

    Args:
        means [N,3] (m, world), quats [N,4] (w,x,y,z), scales [N,3] (m, linear), opacities [N] in
        (0,1), viewmat [4,4] world→camera, K [3,3], width/height [px].

    Returns dict with means2d [N,2] (px), conics [N,3] (a, b, c of the inverse 2D covariance,
    1/px²), depths [N] (camera z, m), radii [N,2] (px half-extents of the region where
    alpha >= 1/255; 0 where culled: behind the near plane or opacity < 1/255).
    """
    R, t = viewmat[:3, :3], viewmat[:3, 3]
    # Intrinsics as Python floats: scalar-tensor ops cost a dispatch each, and K gets no gradient.
    fx, fy, cx, cy = (float(v) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    p_cam = means @ R.T + t
    x, y, z = p_cam.unbind(-1)
    in_front = z > NEAR_PLANE
    inv_z = 1.0 / torch.where(in_front, z, torch.ones_like(z))  # keeps culled entries finite
    # Evaluate the Jacobian at a point clamped to a little beyond the frustum (as 3DGS/gsplat do),
    # so Gaussians far off-screen do not get degenerate, huge footprints.
    tan_x, tan_y = 0.5 * width / fx, 0.5 * height / fy
    ux = torch.clamp(x * inv_z, -(cx / fx + 0.3 * tan_x), (width - cx) / fx + 0.3 * tan_x)
    uy = torch.clamp(y * inv_z, -(cy / fy + 0.3 * tan_y), (height - cy) / fy + 0.3 * tan_y)
    # Σ2d = J W M Mᵀ Wᵀ Jᵀ with M = rot(q)·diag(s): form the two rows of J W M directly (one GEMM
    # and elementwise ops; batched 3x3 matmuls are far slower in PyTorch on CPU).
    Mt = quat_to_rotmat(quats).transpose(1, 2) * scales[:, :, None]  # [N, column j of M, xyz]
    WM = (Mt.reshape(-1, 3) @ R.T).reshape(-1, 3, 3)  # [N, column j, camera axis]
    j0 = (fx * inv_z)[:, None] * (WM[..., 0] - ux[:, None] * WM[..., 2])
    j1 = (fy * inv_z)[:, None] * (WM[..., 1] - uy[:, None] * WM[..., 2])
    a = (j0 * j0).sum(-1) + EPS2D
    b = (j0 * j1).sum(-1)
    c = (j1 * j1).sum(-1) + EPS2D
    det = (a * c - b * b).clamp_min(1e-12)
    conics = torch.stack([c / det, -b / det, a / det], -1)
    means2d = torch.stack([fx * x * inv_z + cx, fy * y * inv_z + cy], -1)
    with torch.no_grad():
        # alpha >= 1/255 iff power <= ln(255 o); the ellipse's x half-extent is sqrt(2 ln(255 o) Σxx).
        level = torch.log(opacities.detach().clamp_min(1e-12) / ALPHA_MIN)
        visible = in_front & (level > 0)
        level = level.clamp_min(0)
        # 0.1 % + 0.01 px margin so rounding never culls a pixel the reference would blend
        rx = torch.sqrt(2 * level * a.detach()) * 1.001 + 0.01
        ry = torch.sqrt(2 * level * c.detach()) * 1.001 + 0.01
        radii = torch.where(visible[:, None], torch.stack([rx, ry], -1), torch.zeros(1, 2, dtype=rx.dtype, device=rx.device))
        radii = torch.nan_to_num(radii, nan=0.0, posinf=0.0)
    return {"means2d": means2d, "conics": conics, "depths": z, "radii": radii}


def _camera_params(viewmat: torch.Tensor, K: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """The 22 floats of csrc/raster.c's Camera: R (row-major), t, fx, fy, cx, cy, the four Jacobian
    clamp limits of :func:`project`, near plane, low-pass."""
    fx, fy, cx, cy = (float(v) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    tan_x, tan_y = 0.5 * width / fx, 0.5 * height / fy
    lims = [cx / fx + 0.3 * tan_x, (width - cx) / fx + 0.3 * tan_x, cy / fy + 0.3 * tan_y, (height - cy) / fy + 0.3 * tan_y]
    head = torch.cat([viewmat[:3, :3].reshape(9), viewmat[:3, 3]]).detach().float()
    return torch.cat([head, torch.tensor([fx, fy, cx, cy, *lims, NEAR_PLANE, EPS2D], dtype=torch.float32)]).contiguous()


class _ProjectCPU(torch.autograd.Function):
    """:func:`project` in C (csrc/raster.c); differentiable w.r.t. means, quats, scales. When a
    gradient is wanted the forward keeps each Gaussian's intermediate values (camera point, rotation,
    Jacobian rows: gs_project_state_floats() floats) for the backward instead of its recomputing
    them; ``reuse_state=False`` recomputes them (the two give the same gradients, tested)."""

    reuse_state = True

    @staticmethod
    def forward(ctx, means, quats, scales, opacities, cam):
        lib = native.lib()
        n = means.shape[0]
        m, q, s, o = (v.detach().float().contiguous() for v in (means, quats, scales, opacities))
        means2d, conics, depths, radii = torch.empty(n, 2), torch.empty(n, 3), torch.empty(n), torch.empty(n, 2)
        keep = _ProjectCPU.reuse_state and any(ctx.needs_input_grad[:3])
        state = torch.empty(n, lib.gs_project_state_floats()) if keep else None
        lib.gs_project_forward(n, cam.data_ptr(), m.data_ptr(), q.data_ptr(), s.data_ptr(), o.data_ptr(),
                               means2d.data_ptr(), conics.data_ptr(), depths.data_ptr(), radii.data_ptr(),
                               state.data_ptr() if keep else None, native.threads())
        ctx.save_for_backward(m, q, s, cam, state)
        ctx.mark_non_differentiable(radii)
        return means2d, conics, depths, radii

    @staticmethod
    def backward(ctx, g_means2d, g_conics, g_depths, _g_radii):
        lib = native.lib()
        m, q, s, cam, state = ctx.saved_tensors
        n = m.shape[0]
        gm2, gc, gd = (torch.zeros(shape) if g is None else g.float().contiguous()
                       for g, shape in ((g_means2d, (n, 2)), (g_conics, (n, 3)), (g_depths, (n,))))
        g_means, g_quats, g_scales = torch.empty(n, 3), torch.empty(n, 4), torch.empty(n, 3)
        lib.gs_project_backward(n, cam.data_ptr(), m.data_ptr(), q.data_ptr(), s.data_ptr(),
                                None if state is None else state.data_ptr(), gm2.data_ptr(), gc.data_ptr(),
                                gd.data_ptr(), g_means.data_ptr(), g_quats.data_ptr(), g_scales.data_ptr(), native.threads())
        return g_means, g_quats, g_scales, None, None


def depth_order(radii: torch.Tensor, depths: torch.Tensor) -> torch.Tensor:
    """Indices [M] int64 of the rendered Gaussians (radii [N,2] > 0), front to back by depths [N]
    (ties by index): the stable argsort the torch backend uses, by a radix sort in C."""
    rr = radii.detach().float().contiguous()
    dp = depths.detach().float().contiguous()
    order = torch.empty(rr.shape[0], dtype=torch.int64)
    m = native.lib().gs_depth_order(rr.shape[0], dp.data_ptr(), rr.data_ptr(), order.data_ptr())
    if m < 0:
        raise MemoryError("gs_depth_order: out of memory")
    return order[:m]


_PAIRS_HINT = [0]  # the last call's pair count: the next ids buffer is sized from it (one call, mostly)


def _tile_lists(means2d: torch.Tensor, radii: torch.Tensor, depths: torch.Tensor, width: int, height: int):
    """C binning: CSR tile offsets [n_tiles+1] int32 and Gaussian ids [pairs] int32, front to back.

    One C call (gs_tile_lists: depth order, tile ranges once, count and scatter); the same lists as
    :func:`_tile_lists_reference`, the step-by-step path, which the tests compare it with."""
    lib = native.lib()
    m2 = means2d.detach().float().contiguous()
    rr = radii.float().contiguous()
    dp = depths.detach().float().contiguous()
    n_tiles = ((width + TILE - 1) // TILE) * ((height + TILE - 1) // TILE)
    offsets = torch.empty(n_tiles + 1, dtype=torch.int32)
    cap = _PAIRS_HINT[0] + _PAIRS_HINT[0] // 4 + 1024
    for _ in range(2):
        ids = torch.empty(cap, dtype=torch.int32)
        pairs = lib.gs_tile_lists(rr.shape[0], m2.data_ptr(), rr.data_ptr(), dp.data_ptr(), width, height,
                                  offsets.data_ptr(), ids.data_ptr(), cap)
        if pairs < 0:
            raise MemoryError("gs_tile_lists: out of memory")
        if pairs <= cap:
            break
        cap = int(pairs)
    _PAIRS_HINT[0] = int(pairs)
    return offsets, ids[: max(int(pairs), 1)]


def _tile_lists_reference(means2d: torch.Tensor, radii: torch.Tensor, depths: torch.Tensor, width: int, height: int):
    """:func:`_tile_lists` step by step: :func:`depth_order`, then gs_bin's counting and filling passes."""
    lib = native.lib()
    order = depth_order(radii, depths)
    m2 = means2d.detach().float().contiguous()
    rr = radii.float().contiguous()
    n_tiles = ((width + TILE - 1) // TILE) * ((height + TILE - 1) // TILE)
    offsets = torch.zeros(n_tiles + 1, dtype=torch.int32)
    pairs = lib.gs_bin(order.numel(), m2.data_ptr(), rr.data_ptr(), order.data_ptr(), width, height, offsets.data_ptr(), None)
    ids = torch.empty(max(int(pairs), 1), dtype=torch.int32)
    if lib.gs_bin(order.numel(), m2.data_ptr(), rr.data_ptr(), order.data_ptr(), width, height, offsets.data_ptr(), ids.data_ptr()) < 0:
        raise MemoryError("gs_bin: out of memory")
    return offsets, ids


class _CompositeCPU(torch.autograd.Function):
    """Alpha compositing by the C library; returns (image [H,W,C], alpha [H,W,1])."""

    @staticmethod
    def forward(ctx, means2d, conics, opacities, colors, radii, offsets, ids, width, height):
        lib = native.lib()
        n, C = colors.shape
        m2, cn, op, col, rr = (v.detach().float().contiguous() for v in (means2d, conics, opacities, colors, radii))
        img = torch.empty(height, width, C, dtype=torch.float32)
        T = torch.empty(height, width, dtype=torch.float32)
        last = torch.empty(height, width, dtype=torch.int32)
        rc = lib.gs_forward(n, C, m2.data_ptr(), rr.data_ptr(), cn.data_ptr(), op.data_ptr(), col.data_ptr(),
                            offsets.data_ptr(), ids.data_ptr(), width, height, img.data_ptr(), T.data_ptr(),
                            last.data_ptr(), native.threads())
        if rc != 0:
            raise MemoryError("gs_forward failed (out of memory)")
        ctx.save_for_backward(m2, rr, cn, op, col, offsets, ids, T, last)
        ctx.size = (width, height)
        ctx.mark_non_differentiable(T)
        return img, (1.0 - T).unsqueeze(-1)

    @staticmethod
    def backward(ctx, grad_img, grad_alpha):
        lib = native.lib()
        m2, rr, cn, op, col, offsets, ids, T, last = ctx.saved_tensors
        width, height = ctx.size
        n, C = col.shape
        gi = grad_img.float().contiguous()
        ga = grad_alpha.float().reshape(height, width).contiguous()
        g_m2, g_cn = torch.empty(n, 2), torch.empty(n, 3)
        g_op, g_col = torch.empty(n), torch.empty(n, C)
        rc = lib.gs_backward(n, C, m2.data_ptr(), rr.data_ptr(), cn.data_ptr(), op.data_ptr(), col.data_ptr(),
                             offsets.data_ptr(), ids.data_ptr(), width, height, T.data_ptr(), last.data_ptr(), gi.data_ptr(), ga.data_ptr(),
                             g_m2.data_ptr(), g_cn.data_ptr(), g_op.data_ptr(), g_col.data_ptr(), native.threads())
        if rc != 0:
            raise MemoryError("gs_backward failed (out of memory)")
        return g_m2, g_cn, g_op, g_col, None, None, None, None, None


def project_forward(means, quats, scales, opacities, viewmat, K, width: int, height: int) -> dict:
    """The C backend's projection and tile lists without autograd (forward-only renders,
    :mod:`splatrl.gs.infer`): the values :func:`rasterize` computes on the ``"cpu"`` backend.

    ``means`` [N,3], ``quats`` [N,4], ``scales`` [N,3], ``opacities`` [N]: contiguous float32 CPU
    tensors; ``viewmat`` [4,4], ``K`` [3,3] float32 tensors. Returns dict means2d [N,2], conics
    [N,3], depths [N], radii [N,2] and the tile lists (offsets, ids) for :func:`composite_forward`."""
    n = means.shape[0]
    m2, cn, dp, rr = torch.empty(n, 2), torch.empty(n, 3), torch.empty(n), torch.empty(n, 2)
    cam = _camera_params(viewmat, K, width, height)
    native.lib().gs_project_forward(n, cam.data_ptr(), means.data_ptr(), quats.data_ptr(), scales.data_ptr(),
                                    opacities.data_ptr(), m2.data_ptr(), cn.data_ptr(), dp.data_ptr(), rr.data_ptr(),
                                    None, native.threads())  # fmt: skip
    offsets, ids = _tile_lists(m2, rr, dp, width, height)
    return {"means2d": m2, "conics": cn, "depths": dp, "radii": rr, "offsets": offsets, "ids": ids}


def composite_forward(proj: dict, opacities: torch.Tensor, colors: torch.Tensor, width: int, height: int):
    """One forward pass of the C compositor, no autograd: (image [H,W,C], transmittance [H,W]) of
    per-Gaussian ``colors`` [N,C] (contiguous float32, C <= 16) at the projection ``proj`` of
    :func:`project_forward`, as :func:`rasterize` composites them on the ``"cpu"`` backend."""
    n, C = colors.shape
    img, T, last = torch.empty(height, width, C), torch.empty(height, width), torch.empty(height, width, dtype=torch.int32)
    rc = native.lib().gs_forward(n, C, proj["means2d"].data_ptr(), proj["radii"].data_ptr(), proj["conics"].data_ptr(),
                                 opacities.data_ptr(), colors.data_ptr(), proj["offsets"].data_ptr(), proj["ids"].data_ptr(),
                                 width, height, img.data_ptr(), T.data_ptr(), last.data_ptr(), native.threads())  # fmt: skip
    if rc != 0:
        raise MemoryError("gs_forward failed (out of memory)")
    return img, T


def project_autograd(means, quats, scales, opacities, viewmat, K, width: int, height: int) -> dict:
    """The C backend's projection with autograd (differentiable w.r.t. means, quats, scales, as
    :func:`rasterize` projects on ``"cpu"``) and its tile lists: dict means2d, conics, depths,
    radii and offsets, ids (of the detached values) for :func:`composite_fisher`."""
    m2, cn, dp, rr = _ProjectCPU.apply(means, quats, scales, opacities, _camera_params(viewmat, K, width, height))
    offsets, ids = _tile_lists(m2, rr, dp, width, height)
    return {"means2d": m2, "conics": cn, "depths": dp, "radii": rr, "offsets": offsets, "ids": ids}


FISHER_GEO = ("mx", "my", "conic_a", "conic_b", "conic_c", "opacity")
"""The screen-space values of each Gaussian that :func:`composite_fisher`'s sums are over."""


def fisher_forward(proj: dict, opacities: torch.Tensor, width: int, height: int) -> tuple[torch.Tensor, torch.Tensor]:
    """What :func:`composite_fisher` needs of the forward pass at the projection ``proj``: the
    final transmittance T [H,W] and the tile-list position at which each pixel stopped [H,W]
    (gs_forward's out_T, out_last). Both follow from the alphas alone (the opacities and the
    projection), never from the colours, so one pass serves every colouring of a view (every Sun
    direction): it composites a single channel of zeros, bit for bit the T and last of any colours."""
    n = opacities.shape[0]
    T, last = torch.empty(height, width), torch.empty(height, width, dtype=torch.int32)
    zeros, img = torch.zeros(n, 1), torch.empty(height, width, 1)
    rc = native.lib().gs_forward(n, 1, proj["means2d"].data_ptr(), proj["radii"].data_ptr(), proj["conics"].data_ptr(),
                                 opacities.data_ptr(), zeros.data_ptr(), proj["offsets"].data_ptr(),
                                 proj["ids"].data_ptr(), width, height, img.data_ptr(), T.data_ptr(), last.data_ptr(),
                                 native.threads())  # fmt: skip
    if rc != 0:
        raise MemoryError("gs_forward failed (out of memory)")
    return T, last


FISHER_TRIU = torch.triu_indices(6, 6)
"""The (row, column) of the 21 packed entries of :func:`composite_fisher`'s ``M21`` (upper triangle, row-major)."""
_FISHER_FULL = torch.zeros(6, 6, dtype=torch.long)
_FISHER_FULL[FISHER_TRIU[0], FISHER_TRIU[1]] = torch.arange(21)
_FISHER_FULL[FISHER_TRIU[1], FISHER_TRIU[0]] = torch.arange(21)
_FISHER_FULL = _FISHER_FULL.reshape(36)


def fisher_full(M21: torch.Tensor) -> torch.Tensor:
    """The symmetric [N,6,6] of :func:`composite_fisher`'s packed ``M21`` [N,21] (one gather)."""
    return M21.index_select(1, _FISHER_FULL).reshape(-1, 6, 6)


def composite_fisher(proj: dict, opacities: torch.Tensor, colors: torch.Tensor, width: int, height: int,
                     background: torch.Tensor | None = None, forward: tuple | None = None) -> dict:
    """The C compositor's Fisher mode (csrc/raster.c, gs_backward_fisher), no autograd: for one
    view, per Gaussian the sums over pixels p and channels ch of the squared derivatives of the
    rendered colour C_p,ch (background ``background`` [C] or None: black), in the form from which
    each Gaussian parameter's diagonal follows exactly (:func:`splatrl.reward.fisher.fisher_diagonal`).

    At a pixel the derivative of C_p,ch w.r.t. a Gaussian's screen-space values z (:data:`FISHER_GEO`)
    is one term, dalpha_ch(p) v(p) with v the same for every channel, and w.r.t. its colour col_ch
    it is w(p) = alpha T. Returns dict ``M21`` [N,21]: the upper triangle (row-major,
    :data:`FISHER_TRIU`; :func:`fisher_full` gives the whole) of the symmetric M [N,6,6] =
    Σ_p (Σ_ch dalpha_ch²) v vᵀ, ``X`` [N,C,6] = Σ_p dalpha_ch w v and ``S`` [N] = Σ_p w², at the
    projection ``proj`` of :func:`project_forward` with ``colors`` [N,C] (contiguous float32) as
    :func:`rasterize` composites them on the ``"cpu"`` backend. ``forward``: the view's
    :func:`fisher_forward` (T, last), computed here when None (it does not depend on the colours:
    pass it to reuse one for all the colourings of a view).
    """
    lib = native.lib()
    n, C = colors.shape
    T, last = fisher_forward(proj, opacities, width, height) if forward is None else forward
    args = (proj["means2d"].data_ptr(), proj["radii"].data_ptr(), proj["conics"].data_ptr(), opacities.data_ptr(),
            colors.data_ptr(), proj["offsets"].data_ptr(), proj["ids"].data_ptr(), width, height)  # fmt: skip
    bg = None if background is None else background.detach().float().reshape(C).contiguous()
    geo, cross, w2 = torch.empty(n, 21), torch.empty(n, 6 * C), torch.empty(n)
    rc = lib.gs_backward_fisher(n, C, *args, T.data_ptr(), last.data_ptr(), None if bg is None else bg.data_ptr(),
                                geo.data_ptr(), cross.data_ptr(), w2.data_ptr(), native.threads())  # fmt: skip
    if rc != 0:
        raise MemoryError("gs_backward_fisher failed (out of memory)")
    return {"M21": geo, "X": cross.reshape(n, C, 6), "S": w2}


def _composite_torch(means2d, conics, opacities, colors, radii, depths, width: int, height: int):
    """Pure-PyTorch reference compositing, dense within each 16x16 tile.

    Every Gaussian whose extent box touches a tile is evaluated at every pixel of that tile; the
    1/255 alpha threshold then decides, exactly as in the definition, so the tiling is only a memory
    bound and not part of the result. Returns (image [H,W,C], alpha [H,W,1]).
    """
    C = colors.shape[1]
    visible = (radii > 0).all(-1)
    order = torch.nonzero(visible).squeeze(1)
    order = order[torch.argsort(depths.detach()[order], stable=True)]
    m2, cn, op, col, rr = means2d[order], conics[order], opacities[order], colors[order], radii[order]
    rows = []
    for y0 in range(0, height, TILE):
        row = []
        for x0 in range(0, width, TILE):
            x1, y1 = min(x0 + TILE, width), min(y0 + TILE, height)
            md = m2.detach()
            touch = ((md[:, 0] + rr[:, 0] >= x0 + 0.5) & (md[:, 0] - rr[:, 0] <= x1 - 0.5)
                     & (md[:, 1] + rr[:, 1] >= y0 + 0.5) & (md[:, 1] - rr[:, 1] <= y1 - 0.5))
            sel = torch.nonzero(touch).squeeze(1)
            ys, xs = torch.meshgrid(torch.arange(y0, y1, device=m2.device) + 0.5,
                                    torch.arange(x0, x1, device=m2.device) + 0.5, indexing="ij")
            pix = torch.stack([xs.reshape(-1), ys.reshape(-1)], -1)  # [P,2]
            d = m2[sel][None, :, :] - pix[:, None, :]  # [P,G,2]
            a, b, c = cn[sel].unbind(-1)
            power = 0.5 * (a * d[..., 0] ** 2 + c * d[..., 1] ** 2) + b * d[..., 0] * d[..., 1]
            alpha = torch.clamp(op[sel] * torch.exp(-power), max=ALPHA_MAX)
            alpha = torch.where(alpha >= ALPHA_MIN, alpha, torch.zeros_like(alpha))
            # A pixel blends the Gaussians up to (not including) the first one whose blending would
            # take T below T_MIN; T only decreases, so "T after >= T_MIN" marks exactly that prefix.
            with torch.no_grad():
                keep = torch.cumprod(1 - alpha, dim=1) >= T_MIN
            alpha = alpha * keep
            T_after = torch.cumprod(1 - alpha, dim=1)
            T_before = torch.cat([torch.ones_like(T_after[:, :1]), T_after[:, :-1]], dim=1)
            img = (alpha * T_before) @ col[sel]  # [P,C]
            acc = 1 - T_after[:, -1:] if sel.numel() else torch.zeros(pix.shape[0], 1, device=pix.device)
            row.append(torch.cat([img, acc], -1).reshape(y1 - y0, x1 - x0, C + 1))
        rows.append(torch.cat(row, dim=1))
    out = torch.cat(rows, dim=0)
    return out[..., :C], out[..., C:]


def _as_tensor(v, dtype=torch.float32, device=None) -> torch.Tensor:
    if isinstance(v, torch.Tensor):
        return v.to(dtype=dtype, device=device if device is not None else v.device)
    return torch.as_tensor(np.asarray(v), dtype=dtype, device=device)


def _check(name: str, t: torch.Tensor, shape: tuple):
    if t.dim() != len(shape) or any(s is not None and s != d for s, d in zip(shape, t.shape)):
        raise ValueError(f"{name} must have shape {tuple('N' if s is None else s for s in shape)}, got {tuple(t.shape)}")


def rasterize(means, quats, scales, opacities, colors, viewmat, K, width: int, height: int,
              background=None, backend: str = "auto", depth: bool = True) -> dict:
    """Render Gaussians into one camera (differentiable w.r.t. means, quats, scales, opacities, colors).

    Args:
        means: [N,3] centres (m, world frame).
        quats: [N,4] orientations (w, x, y, z), need not be normalised.
        scales: [N,3] standard deviations along the local axes (m, linear, > 0).
        opacities: [N] in (0, 1).
        colors: [N,D] per-Gaussian colour for this view (D = 3 for RGB; 1 <= D <= 15).
        viewmat: [4,4] world→camera (OpenCV). K: [3,3] intrinsics (pixel centres at integer + 0.5).
        width, height: image size [px].
        background: [D] colour behind the Gaussians (default black).
        backend: "cpu" (CPU tensors), "torch" (CPU or CUDA), "gsplat" (CUDA) or "auto"
            (:func:`resolve_backend` for the tensors' device: gsplat or torch on CUDA, cpu on CPU).
        depth: whether to render the depth map. False (training: the loss reads colour only) gives
            ``depth`` None and skips compositing the depth channel on the cpu and torch backends;
            rgb, alpha and every gradient are the same as with depth (its channel is composited
            independently of the others).

    Returns dict:
        rgb [H,W,D] composited colour plus (1 - alpha)·background;
        alpha [H,W,1] accumulated opacity;
        depth [H,W,1] expected camera-z depth (m) of the visible Gaussians, Σ w_i z_i / alpha (0 where
        nothing is hit), or None when ``depth`` is False;
        means2d [N,2] projected centres (px; the trainer reads its gradient for densification) and
        radii [N,2] (px half-extents, 0 = not rendered). gsplat: its own tensors in its layout,
        [1,N,2] and [1,N,2] (gsplat < 1.5: [1,N]) unpacked, see :func:`_rasterize_gsplat`;
        gaussian_ids: None, or for gsplat's packed layout the [nnz] ids of the rows of means2d/radii.
    """
    check_backend(backend)
    width, height = int(width), int(height)
    if width < 1 or height < 1:
        raise ValueError(f"image size must be positive, got width={width}, height={height}")
    device = means.device if isinstance(means, torch.Tensor) else None
    means, quats, scales = (_as_tensor(v, device=device) for v in (means, quats, scales))
    opacities, colors = _as_tensor(opacities, device=device), _as_tensor(colors, device=device)
    viewmat, K = _as_tensor(viewmat, device=device), _as_tensor(K, device=device)
    N = means.shape[0]
    _check("means", means, (None, 3))
    _check("quats", quats, (N, 4))
    _check("scales", scales, (N, 3))
    _check("opacities", opacities, (N,))
    if colors.dim() != 2 or colors.shape[0] != N or not 1 <= colors.shape[1] <= MAX_CHANNELS:
        raise ValueError(f"colors must have shape (N={N}, D) with 1 <= D <= {MAX_CHANNELS}, got {tuple(colors.shape)}")
    _check("viewmat", viewmat, (4, 4))
    _check("K", K, (3, 3))
    D = colors.shape[1]
    bg = None if background is None else _as_tensor(background, device=means.device).reshape(-1)
    if bg is not None and bg.numel() != D:
        raise ValueError(f"background must have {D} values (one per colour channel), got {bg.numel()}")

    if backend == "auto":
        backend = resolve_backend("auto", means.device)
    if backend == "gsplat":
        if not means.is_cuda:
            raise ValueError(f"backend 'gsplat' needs CUDA tensors, got tensors on {means.device}; "
                             "use backend='cpu' or 'auto' on CPU")
        out = _rasterize_gsplat(means, quats, scales, opacities, colors, viewmat, K, width, height, bg)
        return out if depth else {**out, "depth": None}
    if backend == "cpu" and means.is_cuda:
        raise ValueError("backend 'cpu' (the C library) runs on CPU tensors; use 'gsplat', 'torch' or 'auto' for CUDA")

    if backend == "cpu":
        m2, cn, dp, rr = _ProjectCPU.apply(means, quats, scales, opacities, _camera_params(viewmat, K, width, height))
        proj = {"means2d": m2, "conics": cn, "depths": dp, "radii": rr}
    else:
        proj = project(means, quats, scales, opacities, viewmat, K, width, height)
    # depth rides along as a channel
    color_depth = torch.cat([colors, proj["depths"][:, None]], -1) if depth else colors
    if backend == "cpu":
        offsets, ids = _tile_lists(proj["means2d"], proj["radii"], proj["depths"], width, height)
        img, alpha = _CompositeCPU.apply(proj["means2d"], proj["conics"], opacities, color_depth, proj["radii"], offsets,
                                         ids, width, height)
    else:
        img, alpha = _composite_torch(proj["means2d"], proj["conics"], opacities, color_depth, proj["radii"],
                                      proj["depths"], width, height)
    rgb = img[..., :D] if depth else img
    if bg is not None:
        rgb = rgb + (1 - alpha) * bg
    return {"rgb": rgb, "alpha": alpha, "depth": depth_map(img[..., D:], alpha) if depth else None, "means2d": proj["means2d"], "radii": proj["radii"],
            "gaussian_ids": None}


def depth_map(weighted_depth: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Expected depth [H,W,1] from the composited depth channel Σ w_i z_i [H,W,1] and the
    accumulated opacity ``alpha`` [H,W,1]: their ratio, 0 where nothing is hit."""
    return torch.where(alpha > 0, weighted_depth / alpha.clamp_min(1e-10), torch.zeros_like(alpha))


def gsplat_available() -> bool:
    """Whether the gsplat package can be imported (it needs CUDA only when it rasterizes)."""
    try:
        import gsplat  # noqa: F401
    except ImportError:
        return False
    return True


def check_backend(preference: str, setting: str = "backend") -> None:
    """ValueError unless ``preference`` is one of :data:`BACKENDS` (``setting`` names it)."""
    if preference not in BACKENDS:
        raise ValueError(f"{setting} must be one of {BACKENDS}, got {preference!r}")


def resolve_device(preference: str, strict: bool = False, setting: str = "backend") -> torch.device:
    """The device that runs a model with backend ``preference`` (one of :data:`BACKENDS`),
    chosen at run time; :func:`resolve_backend` then picks the rasterizer for it.

    CUDA when ``torch.cuda.is_available()`` and the preference may run there ("auto", "gsplat":
    gsplat if installed, else the torch backend on CUDA), else CPU ("cpu" and "torch": the C library
    and the PyTorch reference the tests compare it with; or no CUDA).
    ``strict`` (training): "gsplat" must get what it names, so it raises RuntimeError when CUDA or
    the gsplat package is missing; without it (a stage rendering a saved model) a "gsplat" model
    renders with the C library on CPU. ``setting`` names the preference in the ValueError of an
    unknown one.
    """
    check_backend(preference, setting)
    cuda = torch.cuda.is_available()
    if strict and preference == "gsplat" and not (cuda and gsplat_available()):
        missing = " and ".join(w for w, ok in (("CUDA", cuda), ("the gsplat package", gsplat_available())) if not ok)
        raise RuntimeError(f"{setting} 'gsplat' needs CUDA and the gsplat package; missing: {missing}")
    return torch.device("cuda") if preference in ("auto", "gsplat") and cuda else torch.device("cpu")


def resolve_backend(preference: str, device) -> str:
    """The backend that renders tensors on ``device`` given a backend ``preference`` (one of
    :data:`BACKENDS`), so that a model trained with one backend renders on any machine:

    - CPU: "torch" stays "torch"; "auto", "cpu" and "gsplat" give "cpu" (the C library).
    - CUDA: "auto" and "gsplat" give "gsplat" when gsplat is installed, else "torch"; "torch"
      stays "torch"; "cpu" raises ValueError (the C library cannot read CUDA tensors).
    """
    check_backend(preference)
    if torch.device(device).type != "cuda":
        return "torch" if preference == "torch" else "cpu"
    if preference == "cpu":
        raise ValueError("backend 'cpu' (the C library) runs on CPU tensors; use 'gsplat', 'torch' or 'auto' for CUDA")
    if preference == "torch":
        return "torch"
    return "gsplat" if gsplat_available() else "torch"


def _gsplat_rasterization():
    """gsplat's ``rasterization`` function (a separate function so tests can stand in for it)."""
    try:
        from gsplat import rasterization
    except ImportError as e:
        raise ImportError("backend 'gsplat' needs the gsplat package (pip install gsplat)") from e
    return rasterization


GSPLAT_PACKED = False
"""gsplat's ``packed`` mode as :func:`rasterize` calls it. Unpacked: one camera gives means2d
[1,N,2] and radii [1,N,2] over all N Gaussians (culled ones: radii 0), the layout of the other
backends, for the cost of N rows instead of the visible ones; packed (gsplat's default) returns only
the nnz visible rows plus their ``gaussian_ids``. :meth:`splatrl.gs.train.Densifier.observe`
reads either layout."""


def _rasterize_gsplat(means, quats, scales, opacities, colors, viewmat, K, width, height, bg,
                      packed: bool | None = None) -> dict:
    """gsplat's rasterizer in "RGB+ED" mode (colour plus expected depth), same conventions.

    Args: as :func:`rasterize` (tensors on gsplat's device), ``bg`` None or [D]; ``packed``: gsplat's
    layout (None: :data:`GSPLAT_PACKED`).

    gsplat composites the D colour channels plus camera depth; with ``backgrounds`` it appends the
    depth channel's zero background itself, so it is given the [1,D] colour background only. In
    "RGB+ED" its last channel is already Σ w_i z_i / α (0 where nothing is hit).

    Returns rgb [H,W,D], alpha [H,W,1], depth [H,W,1]; means2d and radii as gsplat returns them
    (means2d keeps the gradient the trainer reads): unpacked means2d [1,N,2], radii [1,N,2]
    (gsplat < 1.5: [1,N]), gaussian_ids None; packed means2d [nnz,2], radii [nnz,2] (or [nnz]),
    gaussian_ids [nnz] (the Gaussian of each row).
    """
    packed = GSPLAT_PACKED if packed is None else bool(packed)
    rasterization = _gsplat_rasterization()
    D = colors.shape[1]
    colors_out, alphas, meta = rasterization(
        means, quats, scales, opacities, colors, viewmat[None], K[None], width, height,
        near_plane=NEAR_PLANE, eps2d=EPS2D, render_mode="RGB+ED", packed=packed,
        backgrounds=None if bg is None else bg[None],
    )
    if tuple(colors_out.shape) != (1, height, width, D + 1) or tuple(alphas.shape) != (1, height, width, 1):
        raise RuntimeError(f"gsplat rasterization returned colours {tuple(colors_out.shape)} and alphas "
                           f"{tuple(alphas.shape)}, expected {(1, height, width, D + 1)} and {(1, height, width, 1)}")
    gaussian_ids = meta.get("gaussian_ids") if packed else None
    if packed and gaussian_ids is None:
        raise RuntimeError("gsplat rasterization(packed=True) returned no meta['gaussian_ids']")
    return {"rgb": colors_out[0, ..., :D], "alpha": alphas[0], "depth": colors_out[0, ..., D:],
            "means2d": meta["means2d"], "radii": meta["radii"], "gaussian_ids": gaussian_ids}


__all__ = ["rasterize", "resolve_backend", "resolve_device", "gsplat_available", "check_backend", "project", "quat_to_rotmat", "num_threads", "set_num_threads", "render_threads", "BACKENDS"]
