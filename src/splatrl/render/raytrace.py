"""Ground-truth ray tracer on open3d's ``RaycastingScene``.

Shading model: the Sun is a directional light of unit irradiance; each hit point receives
``albedo * max(0, n·s) + k_s * max(0, n·h)^shininess`` (Lambert plus Blinn–Phong), multiplied by a
hard shadow term from a shadow ray towards the Sun. There is no ambient or Earth-shine term, so
faces turned away from the Sun and cast shadows are black, as in space imagery; the background is
black, and a frame taken in eclipse is black.
"""

from __future__ import annotations

import numpy as np

from splatrl.render.camera import camera_center, camera_rays


def _open3d():
    """open3d, imported on first use: planning a run imports this module (the config's rules read
    the dataset's Sun contexts) but never ray traces, and importing open3d costs about 2 s."""
    import open3d

    return open3d


class GroundTruthRenderer:
    """Render RGB, depth, mask and normals of a :class:`splatrl.target.Target`.

    Args:
        target: the spacecraft (mesh, per-face albedo and specular weight).
        shininess: Blinn–Phong exponent of the specular lobe (``render.shininess``).
        shadow_bias: offset [m] along the normal for shadow-ray origins (avoids self-hits;
            ``render.shadow_bias``).
    """

    def __init__(self, target, shininess: float, shadow_bias: float, threads: int = 0):
        self.target = target
        self.threads = int(threads)  # open3d ray-casting threads; 0 = all cores
        self._ray_cache: dict = {}
        self.shininess = float(shininess)
        self.shadow_bias = float(shadow_bias)
        o3d = _open3d()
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
            mask bool [H,W], normals float32 [H,W,3] world-frame unit normals facing the camera,
            face int32 [H,W] index of the target face seen (-1 = background; the target's
            ``face_labels[face]`` names the part), lit bool [H,W] pixels in direct sunlight).
        """
        s = np.asarray(sun_dir, dtype=np.float64).reshape(3)
        ns = np.linalg.norm(s)
        if not np.isfinite(ns) or ns == 0:
            raise ValueError(f"sun_dir must be a non-zero finite vector, got {sun_dir!r}")
        s = (s / ns).astype(np.float32)
        dirs, cosz, c = self._rays(viewmat, K, width, height)
        n_pix = width * height
        rays = np.empty((n_pix, 6), dtype=np.float32)
        rays[:, :3] = c
        rays[:, 3:] = dirs
        o3d = _open3d()
        hit = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=self.threads)
        t = hit["t_hit"].numpy()
        mask = np.isfinite(t)
        rgb = np.zeros((n_pix, 3), dtype=np.float32)
        normals = np.zeros((n_pix, 3), dtype=np.float32)
        depth = np.zeros(n_pix, dtype=np.float32)
        face = np.full(n_pix, -1, dtype=np.int32)
        lit_px = np.zeros(n_pix, dtype=bool)
        idx = np.flatnonzero(mask)
        if idx.size:
            f = hit["primitive_ids"].numpy()[idx]
            face[idx] = f
            n = self.face_normals[f]
            d = dirs[idx]
            # Thin parts are seen from both sides: shade the side facing the camera.
            n *= np.where(np.einsum("ij,ij->i", n, d) > 0, -1.0, 1.0).astype(np.float32)[:, None]
            normals[idx] = n
            th = t[idx]
            depth[idx] = th * cosz[idx]
            if not eclipse:
                ndl = n @ s
                lit = np.flatnonzero(ndl > 0)
                if lit.size:
                    shadow_rays = np.empty((lit.size, 6), dtype=np.float32)
                    shadow_rays[:, :3] = c + th[lit, None] * d[lit] + self.shadow_bias * n[lit]
                    shadow_rays[:, 3:] = s
                    occluded = self.scene.test_occlusions(
                        o3d.core.Tensor.from_numpy(shadow_rays), nthreads=self.threads
                    ).numpy()
                    lit = lit[~occluded]
                    lit_px[idx[lit]] = True
                    nl, dl, fl = n[lit], d[lit], f[lit]
                    h = s[None, :] - dl
                    h /= np.sqrt(np.einsum("ij,ij->i", h, h))[:, None]
                    spec = self.specular[fl] * np.maximum(np.einsum("ij,ij->i", nl, h), 0.0) ** self.shininess
                    rgb[idx[lit]] = self.albedo[fl] * ndl[lit, None] + spec[:, None]
        return {
            "rgb": np.minimum(rgb, 1.0).reshape(height, width, 3),
            "depth": depth.reshape(height, width),
            "mask": mask.reshape(height, width),
            "normals": normals.reshape(height, width, 3),
            "face": face.reshape(height, width),
            "lit": lit_px.reshape(height, width),
        }

    def _rays(self, viewmat, K, width: int, height: int):
        """World-frame unit ray directions [H*W,3] float32, their camera-z components [H*W] and the
        camera centre [3]. Camera-frame directions are cached per intrinsics and image size."""
        K = np.asarray(K, dtype=np.float64)
        viewmat = np.asarray(viewmat, dtype=np.float64)
        key = (width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        cached = self._ray_cache.get(key)
        if cached is None:
            if len(self._ray_cache) > 64:
                self._ray_cache.clear()
            d_cam, cosz = camera_rays(K, width, height)
            cached = self._ray_cache[key] = (d_cam.astype(np.float32), cosz.astype(np.float32))
        d_cam, cosz = cached
        R = viewmat[:3, :3].astype(np.float32)
        return d_cam @ R, cosz, camera_center(viewmat).astype(np.float32)
