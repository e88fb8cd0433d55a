"""Images of triangle meshes for the figures: ray-cast shading, per-pixel distance to the ground
truth, and the fixed view directions around the withheld wing."""

from __future__ import annotations

import numpy as np
import trimesh

from splatrl.render.camera import camera_rays, camera_center


def _scene(mesh: trimesh.Trimesh):
    import open3d as o3d

    t = o3d.t.geometry.TriangleMesh()
    t.vertex.positions = o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32))
    t.triangle.indices = o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.int32))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(t)
    return scene


def panel_normal(target) -> np.ndarray:
    """Unit body-frame normal [3] of the wing panels: the dominant direction of the area-weighted
    face normals of the wing parts (sign: positive largest component)."""
    wings = np.isin(target.face_labels, [i for i, n in enumerate(target.label_names) if n.startswith("wing")])
    if not wings.any():
        raise ValueError(f"target has no wing faces (parts {target.label_names})")
    n = np.asarray(target.mesh.face_normals)[wings]
    a = np.asarray(target.mesh.area_faces)[wings]
    w, v = np.linalg.eigh((n * a[:, None]).T @ n)
    e = v[:, -1]
    return e * np.sign(e[np.argmax(np.abs(e))])


def wing_view_dirs(target) -> np.ndarray:
    """Four unit view directions [4,3] (target → camera), 45° between the panel normal and the wing
    axis, tilted 20° about the third axis: both faces of the withheld (+) wing, then both of the
    other wing."""
    w = np.asarray(target.wing_axis_vector, dtype=np.float64)
    w = w / np.linalg.norm(w)
    n = panel_normal(target)
    t = np.cross(w, n)
    dirs = []
    for sw in (1.0, -1.0):
        for sn in (1.0, -1.0):
            d = sn * n + sw * w
            d = np.cos(np.radians(20)) * d / np.linalg.norm(d) + np.sin(np.radians(20)) * t
            dirs.append(d / np.linalg.norm(d))
    return np.stack(dirs)


def mesh_distance_image(mesh: trimesh.Trimesh, gt_mesh: trimesh.Trimesh, viewmat, K, width: int, height: int,
                        light=None) -> dict:  # fmt: skip
    """Ray-cast ``mesh`` into one camera and measure each visible point's distance to ``gt_mesh``.

    Returns dict(mask bool [H,W], shade float32 [H,W] in [0,1] (headlight Lambert on the face
    normals), distance float32 [H,W] [m] (exact point-to-triangle distance to ``gt_mesh``, NaN
    where nothing is hit))."""
    import open3d as o3d

    viewmat = np.asarray(viewmat, dtype=np.float64)
    d_cam, _ = camera_rays(K, width, height)
    d = (d_cam @ viewmat[:3, :3]).astype(np.float32)
    c = camera_center(viewmat).astype(np.float32)
    rays = np.concatenate([np.broadcast_to(c, d.shape), d], 1).astype(np.float32)
    hit = _scene(mesh).cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    mask = np.isfinite(t)
    shade = np.zeros(len(t), np.float32)
    dist = np.full(len(t), np.nan, np.float32)
    if mask.any():
        nrm = hit["primitive_normals"].numpy()[mask]
        shade[mask] = np.abs(np.einsum("ij,ij->i", nrm, d[mask]))
        pts = c + t[mask, None] * d[mask]
        dist[mask] = _scene(gt_mesh).compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    return {"mask": mask.reshape(height, width), "shade": shade.reshape(height, width),
            "distance": dist.reshape(height, width)}  # fmt: skip
