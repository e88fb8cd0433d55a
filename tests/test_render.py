import numpy as np
import pytest

from splatrl.config import default_config
from splatrl.render import GroundTruthRenderer, camera_center, fibonacci_sphere, look_at, pixel_rays
from splatrl.target import TargetConfig, build_target, load_target, save_target


def test_target_dimensions_and_labels(target):
    assert target.span == pytest.approx(1.78, abs=1e-6)
    ext = target.mesh.bounds[1] - target.mesh.bounds[0]
    assert ext[2] == pytest.approx(1.78, abs=1e-6)  # wings along the orbit normal
    assert 0.79 <= ext[1] < 1.0  # bus across (octagon corners) and dish
    assert len(target.face_labels) == len(target.mesh.faces)
    names = set(target.label_names[i] for i in np.unique(target.face_labels))
    assert {"bus", "wing_pos", "wing_neg", "instrument", "antenna"} <= names
    wing = target.label_names.index("wing_pos")
    bus = target.label_names.index("bus")
    # Panels are darker and glossier than the gold foil.
    assert target.albedo[target.face_labels == wing].mean() < target.albedo[target.face_labels == bus].mean()
    assert target.specular[target.face_labels == wing].mean() > target.specular[target.face_labels == bus].mean()
    np.testing.assert_allclose(target.wing_axis_vector, [0, 0, 1])


def test_target_orientation_is_configurable():
    t = build_target(TargetConfig.default(wing_axis="y", panel_normal="z"))
    ext = t.mesh.bounds[1] - t.mesh.bounds[0]
    assert ext[1] == pytest.approx(1.78, abs=1e-6)
    np.testing.assert_allclose(t.wing_axis_vector, [0, 1, 0], atol=1e-12)
    with pytest.raises(ValueError, match="must differ"):
        TargetConfig.default(wing_axis="x", panel_normal="x")


def test_target_roundtrip(tmp_path, target):
    save_target(target, tmp_path)
    t2 = load_target(tmp_path)
    np.testing.assert_allclose(t2.mesh.vertices, target.mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(t2.face_labels, target.face_labels)
    assert t2.span == pytest.approx(target.span)
    with pytest.raises(FileNotFoundError, match="target.json"):
        load_target(tmp_path / "missing")


def test_look_at_conventions():
    vm, K = look_at([0.3, -0.5, 0.8], 25.0, 1.0, 64, 48)
    c = camera_center(vm)
    np.testing.assert_allclose(c / np.linalg.norm(c), np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]))
    R = vm[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # The origin projects to the principal point, in front of the camera.
    p = vm @ np.array([0, 0, 0, 1.0])
    assert p[2] == pytest.approx(25.0)
    uv = K @ (p[:3] / p[2])
    np.testing.assert_allclose(uv[:2], [32, 24])
    # Zoom framing: the sphere's silhouette spans the shorter side (minus the margin) at any range.
    for d in (5.0, 200.0):
        vm, K = look_at([1, 0, 0], d, 1.0, 64, 48)
        half = np.arcsin(1.0 / d)
        assert K[0, 0] * np.tan(half) == pytest.approx(24 / 1.05)
    with pytest.raises(ValueError, match="exceed"):
        look_at([1, 0, 0], 0.5, 1.0, 8, 8)
    with pytest.raises(ValueError, match="non-zero"):
        look_at([0, 0, 0], 5, 1.0, 8, 8)


def test_fibonacci_sphere_is_uniform():
    d = fibonacci_sphere(2000)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.abs(d.mean(axis=0)).max() < 0.01


def _moller_trumbore_any(orig, dirs, tris, eps=1e-9):
    """Independent shadow-ray test: does each ray hit any triangle at t > 1e-6?"""
    v0, v1, v2 = tris[:, 0], tris[:, 1], tris[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    hit = np.zeros(len(orig), dtype=bool)
    for i, (o, d) in enumerate(zip(orig, dirs)):
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > eps
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - v0
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        v = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit[i] = np.any(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6))
    return hit


def test_face_away_from_sun_is_dark_and_facing_is_lit(target):
    r = GroundTruthRenderer(target, **default_config()["render"])
    # Look at the zenith (+x) face of the bus from +x.
    vm, K = look_at([1.0, 0.0, 0.0], 20.0, target.radius, 64, 64)
    lit = r.render(vm, K, 64, 64, [1.0, 0.0, 0.0])
    dark = r.render(vm, K, 64, 64, [-1.0, 0.0, 0.0])
    assert lit["mask"].mean() > 0.1
    assert lit["rgb"][lit["mask"]].mean() > 0.1
    assert dark["rgb"].max() == 0.0  # everything seen from +x faces away from a Sun at -x
    np.testing.assert_array_equal(lit["mask"], dark["mask"])
    ecl = r.render(vm, K, 64, 64, [1.0, 0.0, 0.0], eclipse=True)
    assert ecl["rgb"].max() == 0.0 and ecl["mask"].any()
    assert (lit["rgb"][~lit["mask"]] == 0).all()  # black background
    # Depth is the camera-z range to the surface: the zenith face is nearest.
    assert 18.5 < lit["depth"][lit["mask"]].min() < 19.7


def test_cast_shadows_match_an_independent_ray_test(target):
    r = GroundTruthRenderer(target, **default_config()["render"])
    sun = np.array([0.55, 0.75, 0.37])
    sun /= np.linalg.norm(sun)
    W = H = 48
    vm, K = look_at([0.8, 0.2, 0.55], 20.0, target.radius, W, H)
    out = r.render(vm, K, W, H, sun)
    origin, dirs, cosz = pixel_rays(vm, K, W, H)
    m = out["mask"].reshape(-1)
    n = out["normals"].reshape(-1, 3)
    facing = m & (n @ sun > 0.05)
    t = out["depth"].reshape(-1) / cosz
    pts = origin + t[:, None] * dirs
    idx = np.nonzero(facing)[0]
    blocked = _moller_trumbore_any(pts[idx] + 1e-4 * n[idx], np.broadcast_to(sun, (len(idx), 3)), target.mesh.triangles)
    shade = out["rgb"].reshape(-1, 3)[idx].sum(axis=1)
    assert blocked.sum() >= 5, "this view is chosen so that parts shadow each other"
    assert (shade[blocked] == 0).mean() > 0.97  # shadowed where the ray test says so
    assert (shade[~blocked] > 0).mean() > 0.97  # and lit where it is not
