"""Synthetic posed views rendered from a random Sun-mode Gaussian 'teacher' (tests, benchmarks).

They need no target mesh or ray tracer: a known Gaussian scene is rendered under Sun directions
going round the orbital plane, with depth maps from the same renderer, as a
:class:`splatrl.render.dataset.Views`.
"""

from __future__ import annotations

import numpy as np
import torch

from splatrl.gs.model import GaussianModel
from splatrl.render.camera import fibonacci_sphere, look_at
from splatrl.render.dataset import Views


def teacher_views(n_views: int = 12, size: int = 32, n_gaussians: int = 80, seed: int = 0) -> Views:
    """``n_views`` views [size x size px] of a random teacher of ``n_gaussians`` Gaussians within
    ~1 m of the origin, cameras on a Fibonacci sphere at 6 m, Sun azimuth stepping round the orbit
    plane; depth where the teacher's alpha > 0.5. ``in_cone`` marks views with z > 0.5."""
    if n_views < 1 or size < 8 or n_gaussians < 1:
        raise ValueError(f"teacher_views needs n_views >= 1, size >= 8, n_gaussians >= 1; got {n_views}, {size}, {n_gaussians}")
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n_gaussians, 3)) * 0.35
    teacher = GaussianModel.from_points(pts, rng.uniform(0.3, 0.9, (n_gaussians, 3)),
                                        normals=rng.normal(size=(n_gaussians, 3)),
                                        scales=np.full(n_gaussians, 0.12 * (80 / n_gaussians) ** 0.5),
                                        opacity=0.8, sh_degree=1)
    dirs = fibonacci_sphere(n_views)
    az = np.linspace(0, 2 * np.pi, n_views, endpoint=False)
    suns = np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], 1)
    imgs, depths, masks, vms, Ks = [], [], [], [], []
    with torch.no_grad():
        for d, s in zip(dirs, suns):
            vm, K = look_at(d, 6.0, 1.0, size, size)
            r = teacher.render(vm, K, size, size, s)
            m = r["alpha"][..., 0].numpy() > 0.5
            imgs.append(r["rgb"].clamp(0, 1).numpy())
            depths.append(np.where(m, r["depth"][..., 0].numpy(), 0.0))
            masks.append(m)
            vms.append(vm)
            Ks.append(K)
    f32 = np.float32
    return Views(images=np.stack(imgs).astype(f32), masks=np.stack(masks), depths=np.stack(depths).astype(f32),
                 viewmats=np.stack(vms).astype(f32), Ks=np.stack(Ks).astype(f32), sun_dirs=suns.astype(f32),
                 view_dirs=dirs.astype(f32), true_anomaly=az, eclipse=np.zeros(n_views, bool),
                 in_cone=dirs[:, 2] > 0.5, context=np.arange(n_views), width=size, height=size)
