"""Ground-truth ray tracer on open3d's ``RaycastingScene``.

Shading model: the Sun is a directional light of unit irradiance; each hit point receives
``albedo * max(0, n·s) + k_s * max(0, n·h)^shininess`` (Lambert plus Blinn–Phong), multiplied by a
hard shadow term from a shadow ray towards the Sun. There is no ambient or Earth-shine term, so
faces turned away from the Sun and cast shadows are black, as in space imagery; the background is
black, and a frame taken in eclipse is black.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from splatrl.render.camera import pixel_rays


class GroundTruthRenderer:
    """Render RGB, depth, mask and normals of a :class:`splatrl.target.Target`.

    Args:
        target: the spacecraft (mesh, per-face albedo and specular weight).
        shininess: Blinn–Phong exponent of the specular lobe.
        shadow_bias: offset [m] along the normal for shadow-ray origins (avoids self-hits).
    """

    def __init__(self, target, shininess: float = 40.0, shadow_bias: float = 1e-4):
        self.target = target
        self.shininess = float(shininess)
        self.shadow_bias = float(shadow_bias)
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(np.asarray(target.mesh.vertices, dtype=np.float32))
        mesh.triangle.indices = o3d.core.Tensor(np.asarray(target.mesh.faces, dtype=np.int32))
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(mesh)
        self.face_normals = np.asarray(target.mesh.face_normals, dtype=np.float32)
        self.albedo = np.asarray(target.albedo, dtype=np.float32)
        self.specular = np.asarray(target.specular, dtype=np.float32)

    def render(self, viewmat, K, width: int, height: int, sun_dir, eclipse: bool = False) -> dict:
        """Render one image.

        Args:
            viewmat: [4,4] world→camera (OpenCV). K: [3,3] intrinsics.
            width, height: image size [px].
            sun_dir: [3] unit body-frame direction towards the Sun.
            eclipse: the target is in Earth's shadow (frame is black; depth/mask still returned).

        Returns:
            dict(rgb float32 [H,W,3] in [0,1], depth float32 [H,W] camera-z [m] (0 = background),
            mask bool [H,W], normals float32 [H,W,3] world-frame unit normals facing the camera).
        """
        s = np.asarray(sun_dir, dtype=np.float64).reshape(3)
        ns = np.linalg.norm(s)
        if not np.isfinite(ns) or ns == 0:
            raise ValueError(f"sun_dir must be a non-zero finite vector, got {sun_dir!r}")
        s = (s / ns).astype(np.float32)
        origin, dirs, cosz = pixel_rays(viewmat, K, width, height)
        rays = np.concatenate([origin, dirs], axis=1).astype(np.float32)
        hit = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy()
        prim = hit["primitive_ids"].numpy()
        mask = np.isfinite(t)
        n_pix = width * height
        rgb = np.zeros((n_pix, 3), dtype=np.float32)
        normals = np.zeros((n_pix, 3), dtype=np.float32)
        depth = np.zeros(n_pix, dtype=np.float32)
        idx = np.nonzero(mask)[0]
        if idx.size:
            f = prim[idx]
            n = self.face_normals[f]
            d = dirs[idx].astype(np.float32)
            # Thin parts are seen from both sides: shade the side facing the camera.
            flip = np.sum(n * d, axis=1) > 0
            n[flip] = -n[flip]
            normals[idx] = n
            th = t[idx]
            depth[idx] = th * cosz[idx]
            if not eclipse:
                ndl = n @ s
                lit = ndl > 0
                p = origin[idx].astype(np.float32) + th[:, None] * d
                shadow_rays = np.concatenate(
                    [p[lit] + self.shadow_bias * n[lit], np.broadcast_to(s, (int(lit.sum()), 3))], axis=1
                )
                occluded = np.zeros(idx.size, dtype=bool)
                if shadow_rays.shape[0]:
                    occluded[lit] = self.scene.test_occlusions(o3d.core.Tensor(shadow_rays.astype(np.float32))).numpy()
                vis = (lit & ~occluded).astype(np.float32)
                h = s[None, :] - d
                h /= np.linalg.norm(h, axis=1, keepdims=True)
                spec = self.specular[f] * np.clip(np.sum(n * h, axis=1), 0, None) ** self.shininess
                rgb[idx] = vis[:, None] * (self.albedo[f] * np.clip(ndl, 0, None)[:, None] + spec[:, None])
        return {
            "rgb": np.clip(rgb, 0.0, 1.0).reshape(height, width, 3),
            "depth": depth.reshape(height, width),
            "mask": mask.reshape(height, width),
            "normals": normals.reshape(height, width, 3),
        }
