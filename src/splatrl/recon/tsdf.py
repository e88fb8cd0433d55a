"""Depth maps at fixed full-sphere views and their TSDF fusion into a triangle mesh.

One procedure for every model: the same ``n_views`` Fibonacci view directions, camera range and
zoom framing as the dataset (:func:`mesh_views`), depth from either a Gaussian model
(:func:`gs_depth_maps`) or the ground-truth ray tracer (:func:`gt_depth_maps`, the floor that shows
what meshing alone costs), fused by :func:`fuse_tsdf`.

Fusion uses Open3D's tensor ``VoxelBlockGrid``. The legacy ``ScalableTSDFVolume`` of open3d 0.20
returns an empty mesh even for one flat float depth map at 2 m (its block allocation rescales float
depth by 1000; tests/test_recon_tsdf.py pins this down), which is why it is not used.
"""

from __future__ import annotations

import numpy as np
import trimesh

from splatrl.render.camera import fibonacci_sphere, look_at

MESH_FILE = "mesh.ply"
"""The fused TSDF mesh in a ``mesh`` stage folder (the stage exports :func:`fuse_tsdf`'s mesh to it)."""
BLOCK_RESOLUTION = 8  # voxels per block edge of the VoxelBlockGrid
INITIAL_BLOCKS = 4096  # initial hash-map capacity; open3d grows it as blocks are touched


def mesh_views(n_views: int, distance: float, radius: float, width: int, height: int):
    """Cameras of the fusion views: ``n_views`` Fibonacci directions, each at ``distance`` [m]
    looking at the origin with the dataset's zoom framing of a sphere of ``radius`` [m].

    Returns (viewmats [n,4,4] float64 world→camera (OpenCV), Ks [n,3,3] float64, view_dirs [n,3])."""
    dirs = fibonacci_sphere(int(n_views))
    cams = [look_at(d, distance, radius, width, height) for d in dirs]
    return np.stack([c[0] for c in cams]), np.stack([c[1] for c in cams]), dirs


def gt_depth_maps(target, viewmats, Ks, width: int, height: int) -> np.ndarray:
    """Ray-traced camera-z depth [n,H,W] float32 [m] of ``target`` (0 = background)."""
    from splatrl.render.raytrace import GroundTruthRenderer

    # Depth alone: eclipse=True skips shading, so neither the Sun nor the shading settings
    # (config section render) enter; these placeholders are never read.
    renderer = GroundTruthRenderer(target, shininess=1.0, shadow_bias=0.0)
    sun = np.array([1.0, 0.0, 0.0])
    return np.stack([renderer.render(vm, K, width, height, sun, eclipse=True)["depth"] for vm, K in zip(viewmats, Ks)])


def _bin_channels(z: "torch.Tensor", edges: np.ndarray) -> "torch.Tensor":
    """Per-Gaussian channels [N, 2B-2] for camera depths ``z`` [N]: the indicator and z·indicator
    of the depth bin each Gaussian falls in (``edges`` [B+1]; depths outside go to the end bins),
    for bins 0..B-2. The last bin's composite follows from the rasterizer's accumulated opacity
    and expected depth, so it needs no channels."""
    import torch

    B = len(edges) - 1
    idx = torch.bucketize(z, torch.as_tensor(edges[1:-1], dtype=z.dtype, device=z.device), right=True)  # 0..B-1
    ind = torch.nn.functional.one_hot(idx, B).to(z.dtype)[:, : B - 1]
    return torch.cat([ind, ind * z[:, None]], 1)


def median_depth(model, viewmat, K, width: int, height: int, z_lo: float, z_hi: float, bins: int):
    """Median camera-z depth of a Gaussian model in one view.

    The composited weights w_i = T_i α_i of each pixel form its depth distribution (they sum to the
    accumulated opacity α). The Gaussians are put into ``bins`` depth bins over [z_lo, z_hi] [m];
    the rasterizer composites each bin's weight and weighted depth as colour channels (the last
    bin's are the totals α and α·expected depth minus the other bins', so 16 bins take 30 channels:
    two compositing passes on the C path, one projection).
    The median bin is the first whose cumulative weight reaches α/2; the depth returned is that
    bin's weighted mean depth. Unlike the expected depth Σ w_i z_i / α, this does not land between
    a semi-transparent front surface and the surface behind it.

    ``model``: a :class:`splatrl.gs.model.GaussianModel` or its forward-only
    :class:`splatrl.gs.infer.Renderer` (the same depths; :func:`gs_depth_maps` makes one for all views).

    Returns (depth [H,W] float32 [m], 0 where α = 0; alpha [H,W] float32).
    """
    import torch

    from splatrl.gs.infer import Renderer

    renderer = model if isinstance(model, Renderer) else Renderer(model)
    with torch.no_grad():
        means = renderer.model.means.detach()
        vm = torch.as_tensor(np.asarray(viewmat), dtype=torch.float32, device=means.device)
        z = means @ vm[2, :3] + vm[2, 3]
        edges = np.linspace(z_lo, z_hi, bins + 1)
        out = renderer.composite(renderer.camera(vm, np.asarray(K), width, height), _bin_channels(z, edges))
        img = out["image"].cpu().numpy().astype(np.float64)  # [H,W,2B-2]
        alpha = out["alpha"][..., 0].cpu().numpy().astype(np.float64)
        total_m = alpha * out["depth"][..., 0].cpu().numpy()  # Σ w_i z_i over all bins
    w, m = img[..., : bins - 1], img[..., bins - 1 :]
    w = np.concatenate([w, np.maximum(alpha - w.sum(-1), 0.0)[..., None]], -1)
    m = np.concatenate([m, np.maximum(total_m - m.sum(-1), 0.0)[..., None]], -1)
    cum = np.cumsum(w, axis=-1)
    b = np.argmax(cum >= 0.5 * alpha[..., None], axis=-1)
    wb = np.take_along_axis(w, b[..., None], -1)[..., 0]
    mb = np.take_along_axis(m, b[..., None], -1)[..., 0]
    depth = np.where((alpha > 0) & (wb > 1e-6), mb / np.maximum(wb, 1e-12), 0.0).astype(np.float32)
    return depth, alpha.astype(np.float32)


def gs_depth_maps(model, viewmats, Ks, width: int, height: int, mode: str, alpha_threshold: float,
                  z_range: tuple[float, float] | None = None, bins: int = 32):
    """Depth maps of a Gaussian model at the given cameras, pixels with α < ``alpha_threshold`` set to 0,
    rendered by the forward-only path (:class:`splatrl.gs.infer.Renderer`, one for all views).

    Args:
        mode: ``"median"`` (:func:`median_depth`; needs ``z_range`` = (z_lo, z_hi) [m]) or
            ``"expected"`` (the rasterizer's Σ w_i z_i / α).

    Returns (depth [n,H,W] float32 [m], 0 = left out; alpha [n,H,W] float32)."""
    import torch

    from splatrl.gs.infer import Renderer
    from splatrl.gs.raster import render_threads

    if mode not in ("median", "expected"):
        raise ValueError(f"depth mode must be 'median' or 'expected', got {mode!r}")
    if mode == "median" and z_range is None:
        raise ValueError("median depth needs z_range=(z_lo, z_hi)")
    depths, alphas = [], []
    with render_threads(), torch.no_grad():
        renderer = Renderer(model)
        for vm, K in zip(viewmats, Ks):
            if mode == "median":
                d, a = median_depth(renderer, vm, K, width, height, z_range[0], z_range[1], bins)
            else:
                r = renderer.render(vm, K, width, height, np.zeros(3))
                d, a = r["depth"][..., 0].cpu().numpy(), r["alpha"][..., 0].cpu().numpy()
            depths.append(np.where(a >= alpha_threshold, d, 0.0).astype(np.float32))
            alphas.append(a.astype(np.float32))
    return np.stack(depths), np.stack(alphas)


def canonical_mesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """The mesh with vertices in lexicographic order and faces sorted (each face rotated to start
    at its smallest index, orientation kept), so the same surface always gives the same file
    whatever order a multi-threaded extraction produced.

    Vertices at exactly the same position are merged first: Open3D's block-wise marching cubes
    emits a few such pairs where a surface crosses a block boundary (0-8 of about 10^5 vertices in
    4 of the 14 meshes of one default run), and the order between two equal vertices is the
    threads' order, so without the merge the faces that use them changed index from run to run (the
    same surface, a different ``mesh.ply``). Faces that the merge leaves with a repeated vertex are
    dropped, as are repeated faces. A mesh without coincident vertices keeps its vertex and face
    order."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    order = np.lexsort(vertices.T[::-1])
    v = vertices[order]
    fresh = np.r_[True, np.any(v[1:] != v[:-1], axis=1)] if len(v) else np.zeros(0, bool)
    group = np.cumsum(fresh) - 1  # sorted position -> merged vertex
    inv = np.empty_like(order)
    inv[order] = group
    v, f = v[fresh], inv[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    shift = np.argmin(f, axis=1)
    f = np.take_along_axis(f, (shift[:, None] + np.arange(3)[None]) % 3, axis=1)
    f = np.unique(f, axis=0)  # sorted rows, repeats dropped
    return trimesh.Trimesh(vertices=v, faces=f, process=False)


def fuse_tsdf(depths, viewmats, Ks, voxel_size: float, truncation: float, depth_max: float,
              min_views: int = 1) -> trimesh.Trimesh:
    """Fuse camera-z depth maps into a triangle mesh with Open3D's ``VoxelBlockGrid``.

    Args:
        depths: [n,H,W] camera-z depth [m]; 0 (or > depth_max) = no measurement.
        viewmats: [n,4,4] world→camera (OpenCV). Ks: [n,3,3] intrinsics.
        voxel_size: voxel edge [m]. truncation: TSDF truncation distance [m] (>= voxel_size).
        depth_max: largest depth integrated [m].
        min_views: voxels integrated from fewer views are not part of the surface (each view adds
            weight 1; open3d keeps voxels whose weight exceeds its threshold, min_views - 0.5).

    Returns the marching-cubes mesh in the world frame (:func:`canonical_mesh` order).
    Raises ValueError when no surface comes out (no valid depth, or every voxel below the weight).
    """
    import open3d as o3d
    import open3d.core as o3c

    depths = np.asarray(depths, dtype=np.float32)
    if depths.ndim != 3 or len(depths) != len(viewmats) or len(depths) != len(Ks):
        raise ValueError(f"depths must be [n,H,W] with one viewmat and K each, got {depths.shape}, "
                         f"{len(viewmats)} viewmats, {len(Ks)} Ks")  # fmt: skip
    if not 0 < voxel_size <= truncation:
        raise ValueError(f"need 0 < voxel_size <= truncation, got voxel_size={voxel_size}, truncation={truncation}")
    if not np.isfinite(depths).all():
        raise ValueError("depth maps hold non-finite values")
    if not (depths > 0).any():
        raise ValueError("no valid depth pixel to fuse (every depth map is empty)")
    dev = o3c.Device("CPU:0")
    vbg = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight"), attr_dtypes=(o3c.float32, o3c.float32), attr_channels=((1), (1)),
        voxel_size=float(voxel_size), block_resolution=BLOCK_RESOLUTION,
        block_count=INITIAL_BLOCKS, device=dev,
    )  # fmt: skip
    mult = float(truncation / voxel_size)
    for d, vm, K in zip(depths, viewmats, Ks):
        if not ((d > 0) & (d <= depth_max)).any():
            continue
        img = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(d[..., None])))
        Kt = o3c.Tensor(np.asarray(K, dtype=np.float64))
        Et = o3c.Tensor(np.asarray(vm, dtype=np.float64))
        try:
            coords = vbg.compute_unique_block_coordinates(img, Kt, Et, 1.0, float(depth_max),
                                                          trunc_voxel_multiplier=mult)  # fmt: skip
        except RuntimeError as e:  # open3d raises when a frame's pixels touch no block (all beyond depth_max)
            if "No block is touched" in str(e):
                continue
            raise
        vbg.integrate(coords, img, Kt, Et, 1.0, float(depth_max), trunc_voxel_multiplier=mult)
    try:
        mesh = vbg.extract_triangle_mesh(weight_threshold=float(min_views) - 0.5)
    except RuntimeError as e:  # open3d 0.20 fails to attach (absent) colours to an empty mesh
        raise ValueError(f"TSDF fusion gave no surface (min_views={min_views}): {e}") from e
    v = mesh.vertex.positions.numpy()
    f = mesh.triangle.indices.numpy()
    if len(f) == 0:
        raise ValueError(f"TSDF fusion gave no surface (min_views={min_views})")
    return canonical_mesh(v, f)
