"""Pinhole cameras in the OpenCV convention (x right, y down, z forward).

``viewmat`` is the 4x4 world→camera transform, ``K`` the 3x3 intrinsics with the principal point
at the image centre (pixel centres at integer + 0.5). The chaser camera always points at the target
centre, and images use zoom framing: the focal length is chosen so the target's bounding sphere
just fills the shorter image side at any range, so an image depends on view direction and Sun only.
"""

from __future__ import annotations

import numpy as np


def look_at(view_dir, distance: float, radius: float, width: int, height: int, margin: float = 1.05):
    """Camera at ``distance * view_dir`` looking at the origin.

    Args:
        view_dir: [3] direction from the target centre to the camera (normalised here).
        distance: camera range [m]; must exceed ``radius``.
        radius: bounding-sphere radius of the target [m].
        width, height: image size [px].
        margin: the sphere's silhouette spans ``1/margin`` of the shorter image side.

    Returns:
        (viewmat [4,4] float64 world→camera, K [3,3] float64).
    """
    v = np.asarray(view_dir, dtype=np.float64).reshape(3)
    nv = np.linalg.norm(v)
    if not np.isfinite(nv) or nv == 0:
        raise ValueError(f"view_dir must be a non-zero finite vector, got {view_dir!r}")
    if distance <= radius:
        raise ValueError(f"camera distance {distance} m must exceed the bounding radius {radius} m")
    v = v / nv
    c = distance * v
    f = -v  # camera z (forward) points at the target centre
    # Body +z (orbit normal) is "up" unless the view is along it; then body +x.
    up = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    down = -(up - np.dot(up, f) * f)
    down /= np.linalg.norm(down)
    right = np.cross(down, f)
    R = np.stack([right, down, f])
    viewmat = np.eye(4)
    viewmat[:3, :3] = R
    viewmat[:3, 3] = -R @ c
    half = np.arcsin(radius / distance)
    focal = (min(width, height) / 2.0) / (np.tan(half) * margin)
    K = np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])
    return viewmat, K


def camera_center(viewmat) -> np.ndarray:
    """World position [3] of the camera of a world→camera ``viewmat``."""
    viewmat = np.asarray(viewmat, dtype=np.float64)
    R, t = viewmat[:3, :3], viewmat[:3, 3]
    return -R.T @ t


def camera_rays(K, width: int, height: int):
    """Camera-frame unit directions [H*W,3] through pixel centres (row-major) and their z
    components [H*W] (depth = range * cos)."""
    K = np.asarray(K, dtype=np.float64)
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1).reshape(-1, 3)
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    return d_cam, d_cam[:, 2].copy()


def pixel_rays(viewmat, K, width: int, height: int):
    """World-frame ray origins [H*W,3] and unit directions [H*W,3] through pixel centres, plus the
    camera-z component of each unit direction [H*W] (depth = t * cos)."""
    viewmat = np.asarray(viewmat, dtype=np.float64)
    d_cam, cosz = camera_rays(K, width, height)
    d_world = d_cam @ viewmat[:3, :3]  # R^T d for each row
    origin = np.broadcast_to(camera_center(viewmat), d_world.shape)
    return origin, d_world, cosz


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` near-uniform unit vectors [n,3] on the sphere (Fibonacci lattice, z from +1 to -1)."""
    if n < 1:
        raise ValueError(f"fibonacci_sphere needs n >= 1, got {n}")
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
