"""TSDF fusion (Open3D VoxelBlockGrid) and the depth maps it fuses."""

import numpy as np
import pytest
import torch
import trimesh

from splatrl.recon.metrics import sample_surface, surface_distances
from splatrl.recon.tsdf import canonical_mesh, fuse_tsdf, gt_depth_maps, median_depth, mesh_views


def _flat_view(depth_m=2.0, size=64, f=50.0):
    K = np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])
    return np.full((size, size), depth_m, np.float32), K


def test_legacy_scalable_tsdf_is_empty_for_float_depth_where_voxel_block_grid_works():
    """Why fuse_tsdf uses the tensor VoxelBlockGrid: open3d 0.20's legacy ScalableTSDFVolume gives
    no mesh for one flat float depth map at 2 m, UniformTSDFVolume and VoxelBlockGrid do."""
    import open3d as o3d

    depth, K = _flat_view()
    size = depth.shape[0]
    intr = o3d.camera.PinholeCameraIntrinsic(size, size, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        o3d.geometry.Image(np.zeros((size, size, 3), np.uint8)), o3d.geometry.Image(depth), depth_scale=1.0,
        depth_trunc=10.0, convert_rgb_to_intensity=False)
    integ = o3d.pipelines.integration
    scalable = integ.ScalableTSDFVolume(voxel_length=0.02, sdf_trunc=0.06, color_type=integ.TSDFVolumeColorType.NoColor)
    scalable.integrate(rgbd, intr, np.eye(4))
    assert len(scalable.extract_triangle_mesh().triangles) == 0
    uniform = integ.UniformTSDFVolume(length=4.0, resolution=200, sdf_trunc=0.06,
                                      color_type=integ.TSDFVolumeColorType.NoColor, origin=np.array([-2.0, -2.0, 0.0]))
    uniform.integrate(rgbd, intr, np.eye(4))
    assert len(uniform.extract_triangle_mesh().triangles) > 1000
    mesh = fuse_tsdf(depth[None], np.eye(4)[None], K[None], voxel_size=0.02, truncation=0.06, depth_max=10.0)
    assert len(mesh.faces) > 1000
    np.testing.assert_allclose(mesh.vertices[:, 2], 2.0, atol=0.01)  # the plane, within half a voxel
    # the plane's extent is the view's frustum at 2 m: half-width 2 * 32 / 50 = 1.28 m
    assert np.abs(mesh.vertices[:, 0]).max() == pytest.approx(1.28, abs=0.05)


def test_fusion_without_a_surface_raises():
    depth, K = _flat_view()
    with pytest.raises(ValueError, match="no valid depth"):
        fuse_tsdf(np.zeros_like(depth)[None], np.eye(4)[None], K[None], 0.02, 0.06, 10.0)
    with pytest.raises(ValueError, match="no surface"):
        fuse_tsdf(depth[None], np.eye(4)[None], K[None], 0.02, 0.06, 10.0, min_views=2)  # one view only
    with pytest.raises(ValueError, match="voxel_size <= truncation"):
        fuse_tsdf(depth[None], np.eye(4)[None], K[None], 0.1, 0.05, 10.0)


def test_tsdf_of_ground_truth_depth_reproduces_the_mesh(target):
    """The ground-truth floor: fusing the ray tracer's own depth at 48 full-sphere views gives the
    target back within a small normalized Chamfer distance (the meshing step's own cost)."""
    D, r = target.span, target.radius
    vm, K, _ = mesh_views(48, 20.0, r, 96, 96)
    depth = gt_depth_maps(target, vm, K, 96, 96)
    assert (depth > 0).mean() > 0.1
    mesh = fuse_tsdf(depth, vm, K, 0.0075 * D, 0.0225 * D, 20.0 + 2 * r)
    pred, _ = sample_surface(mesh, 30000, 0)
    gt, _ = sample_surface(target.mesh, 30000, 1)
    d = surface_distances(pred, gt)
    assert d["chamfer"] / D < 0.005
    assert d["hd95"] / D < 0.01
    # determinism: the same depth maps give the same arrays (canonical vertex and face order)
    again = fuse_tsdf(depth, vm, K, 0.0075 * D, 0.0225 * D, 20.0 + 2 * r)
    np.testing.assert_array_equal(mesh.vertices, again.vertices)
    np.testing.assert_array_equal(mesh.faces, again.faces)


def test_canonical_mesh_keeps_orientation():
    v = np.array([[1.0, 0, 0], [0, 0, 0], [0, 1, 0], [1, 1, 0]])
    f = np.array([[0, 2, 1], [0, 3, 2]])
    m = canonical_mesh(v, f)
    assert m.vertices[0].tolist() == [0, 0, 0]
    # same surface normals (orientation) after reordering
    from trimesh import Trimesh

    np.testing.assert_allclose(np.sort(m.face_normals, 0), np.sort(Trimesh(v, f, process=False).face_normals, 0))



def test_canonical_mesh_merges_coincident_vertices_whatever_their_order():
    """Two equal vertices (as Open3D's block-wise extraction emits at a block boundary) given in
    either order give the same arrays: the merge, not the threads, decides the faces' indices."""
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [1, 0, 0], [2, 0.5, 0]])  # 1 and 4 coincide
    f = np.array([[0, 1, 2], [4, 3, 2], [4, 5, 3]])
    m = canonical_mesh(v, f)
    swap = np.array([0, 4, 2, 3, 1, 5])  # the coincident pair in the other order
    m2 = canonical_mesh(v[swap], np.argsort(swap)[f])
    np.testing.assert_array_equal(m.vertices, m2.vertices)
    np.testing.assert_array_equal(m.faces, m2.faces)
    assert len(m.vertices) == 5 and len(m.faces) == 3
    assert m.area == pytest.approx(trimesh.Trimesh(v, f, process=False).area)
    # a face the merge collapses is dropped, and a repeated face kept once
    v3 = np.array([[0.0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 0]])
    m3 = canonical_mesh(v3, np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3]]))
    assert m3.vertices.tolist() == [[0, 0, 0], [0, 1, 0], [1, 0, 0]] and m3.faces.tolist() == [[0, 2, 1]]
    # without coincident vertices nothing is merged
    assert len(canonical_mesh(v[:4], np.array([[0, 1, 2], [1, 3, 2]])).vertices) == 4

def _two_layers(front_opacity=0.2):
    """Gaussians on two parallel planes 1 m apart seen from +x at 6 m: a semi-transparent front
    (x = 0.5, depth 5.5 m) and an opaque back (x = -0.5, depth 6.5 m)."""
    from splatrl.gs.model import GaussianModel

    y, z = np.meshgrid(np.linspace(-0.6, 0.6, 25), np.linspace(-0.6, 0.6, 25))
    lay = np.c_[np.zeros(y.size), y.ravel(), z.ravel()]
    pts = np.concatenate([lay + [0.5, 0, 0], lay - [0.5, 0, 0]])
    m = GaussianModel.from_points(pts, np.full((len(pts), 3), 0.5), scales=np.full(len(pts), 0.03), opacity=0.5,
                                  sh_degree=0)  # fmt: skip
    op = np.r_[np.full(y.size, front_opacity), np.full(y.size, 0.99)]
    with torch.no_grad():
        m.opacity_logits.copy_(torch.logit(torch.tensor(op, dtype=torch.float32)))
    return m


def test_median_depth_stays_on_the_front_surface_where_expected_depth_lands_between():
    from splatrl.render.camera import look_at

    model = _two_layers()
    vm, K = look_at([1.0, 0, 0], 6.0, 1.0, 32, 32)
    depth, alpha = median_depth(model, vm, K, 32, 32, 5.0, 7.0, bins=16)
    with torch.no_grad():
        r = model.render(vm, K, 32, 32, np.zeros(3))
    c = slice(12, 20)
    expected = r["depth"][..., 0].numpy()[c, c]
    assert alpha[c, c].min() > 0.95
    np.testing.assert_allclose(alpha, r["alpha"][..., 0].numpy(), atol=1e-5)
    np.testing.assert_allclose(depth[c, c], 5.5, atol=0.01)  # the front plane
    assert expected.min() > 5.7 and expected.max() < 6.3  # between the planes, on neither
    # an opaque front: median and expected agree
    depth2, _ = median_depth(_two_layers(0.99), vm, K, 32, 32, 5.0, 7.0, bins=16)
    np.testing.assert_allclose(depth2[c, c], 5.5, atol=0.01)


@pytest.mark.parametrize("mode", ["median", "expected"])
def test_mesh_depth_through_the_forward_only_path_is_the_models_render_bit_for_bit(mode, target, monkeypatch):
    """The mesh stage's depth views (24 of them here, 16 bins: two compositing passes per view) by
    the forward-only renderer equal those of the model's own render and rasterize; so do the meshes."""
    from splatrl.gs.infer import Renderer
    from splatrl.gs.model import GaussianModel
    from splatrl.recon.tsdf import gs_depth_maps

    pts, _ = sample_surface(target.mesh, 6000, seed=0)
    model = GaussianModel.from_points(pts, np.full((len(pts), 3), 0.5), scales=np.full(len(pts), 0.02), opacity=0.7,
                                      backend="cpu")  # fmt: skip
    with torch.no_grad():
        model.opacity_logits.add_(torch.randn(len(pts), generator=torch.Generator().manual_seed(0)))
    r, dist, size = target.radius, 20.0, 48
    vm, K, _ = mesh_views(24, dist, r, size, size)

    def depths():
        return gs_depth_maps(model, vm, K, size, size, mode, 0.5, (dist - r, dist + r), 16)

    fast = depths()
    monkeypatch.setattr(Renderer, "fast_path", False)
    ref = depths()
    assert np.array_equal(fast[0], ref[0]) and np.array_equal(fast[1], ref[1]) and (fast[0] > 0).mean() > 0.05
    D = float(target.span)
    meshes = [fuse_tsdf(d, vm, K, 0.01 * D, 0.03 * D, dist + r + 0.03 * D, 2) for d in (fast[0], ref[0])]
    assert len(meshes[0].faces) > 100
    assert np.array_equal(meshes[0].vertices, meshes[1].vertices) and np.array_equal(meshes[0].faces, meshes[1].faces)
