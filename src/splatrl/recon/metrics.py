"""Surface metrics between a reconstructed and the ground-truth surface (the paper's eqs. 16–18),
plus the F-score and per-part (withheld-wing) restrictions.

All distances are in the units of the input points (metres here), un-normalized; callers divide
by the characteristic span D.
"""

from __future__ import annotations

import numpy as np
import trimesh


def _points(name: str, pts) -> np.ndarray:
    a = np.asarray(pts, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0:
        raise ValueError(f"{name} must be a non-empty [N,3] array, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} holds non-finite coordinates")
    return a


def nearest(src, dst) -> tuple[np.ndarray, np.ndarray]:
    """For each point of ``src`` [N,3], the distance [N] to its nearest point of ``dst`` [M,3] and that
    point's index [N] (exact, k-d tree)."""
    from scipy.spatial import cKDTree

    src, dst = _points("src", src), _points("dst", dst)
    d, i = cKDTree(dst).query(src, k=1, workers=-1)
    return d, i


def distance_summary(d_pred_gt: np.ndarray, d_gt_pred: np.ndarray) -> dict:
    """Eqs. (16)–(18) from the two directed nearest-neighbour distance sets.

    d_CD = ½ [mean d_pred→gt + mean d_gt→pred]; with D the union of both sets, HD = max D and
    HD95 = the 95th percentile of D (linear interpolation). An empty set contributes nothing to D;
    its Chamfer term is replaced by the other set's mean (so a part the prediction misses entirely
    scores its completeness distance)."""
    a, b = np.asarray(d_pred_gt, dtype=np.float64), np.asarray(d_gt_pred, dtype=np.float64)
    if a.size == 0 and b.size == 0:
        raise ValueError("both directed distance sets are empty")
    ma = float(a.mean()) if a.size else float(b.mean())
    mb = float(b.mean()) if b.size else ma
    union = np.concatenate([a, b])
    return {"chamfer": 0.5 * (ma + mb), "hd95": float(np.percentile(union, 95.0)), "hd": float(union.max()),
            "accuracy": ma, "completeness_distance": mb}  # fmt: skip


def surface_distances(pred_pts, gt_pts) -> dict:
    """Symmetric Chamfer distance, 95th-percentile and full Hausdorff distance (eqs. 16–18).

    Args:
        pred_pts: [N,3] points on the predicted surface. gt_pts: [M,3] points on the ground truth.

    Returns dict(chamfer, hd95, hd) in the points' units (un-normalized), plus ``accuracy``
    (mean pred→gt distance) and ``completeness_distance`` (mean gt→pred distance).
    """
    d_pg, _ = nearest(pred_pts, gt_pts)
    d_gp, _ = nearest(gt_pts, pred_pts)
    return distance_summary(d_pg, d_gp)


def fscore(d_pred_gt: np.ndarray, d_gt_pred: np.ndarray, threshold: float) -> dict:
    """Tanks-and-Temples F-score at ``threshold``: precision = share of predicted points within it of
    the ground truth, recall = share of ground-truth points within it of the prediction, F = their
    harmonic mean (0 when both are 0)."""
    p = float(np.mean(np.asarray(d_pred_gt) <= threshold))
    r = float(np.mean(np.asarray(d_gt_pred) <= threshold))
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return {"fscore": f, "precision": p, "recall": r}


def sample_surface(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points [n,3] uniform by area on ``mesh`` and their face indices [n] (seeded)."""
    if len(mesh.faces) == 0 or not mesh.area > 0:
        raise ValueError(f"cannot sample an empty mesh ({len(mesh.faces)} faces, area {mesh.area})")
    pts, fid = trimesh.sample.sample_surface(mesh, int(n), seed=int(seed))
    return np.asarray(pts, dtype=np.float64), np.asarray(fid, dtype=np.int64)


def evaluate_surface(pred_pts, gt_pts, gt_part, part_id: int, threshold: float, scale: float) -> dict:
    """All surface metrics of one reconstruction, in the common frame (no alignment).

    Args:
        pred_pts: [N,3] points sampled on the predicted surface [m].
        gt_pts: [M,3] points sampled on the ground truth [m]; ``gt_part`` [M] their part labels.
        part_id: label of the part reported separately (the withheld wing).
        threshold: F-score / completeness threshold [m].
        scale: the characteristic span D [m]; every ``*`` length is also given divided by it.

    Returns dict: chamfer, hd95, hd (÷ D) and ``*_m`` (metres); fscore, precision, recall at
    ``threshold``; wing_chamfer, wing_hd95, wing_hd (÷ D): eqs. 16–18 over the ground-truth wing
    points and the predicted points whose nearest ground-truth point is on the wing;
    wing_completeness: share of the wing's ground-truth points within ``threshold`` of the
    prediction; threshold (÷ D) and threshold_m.
    """
    if not scale > 0:
        raise ValueError(f"scale (the span D) must be positive, got {scale!r}")
    gt_part = np.asarray(gt_part)
    d_pg, i_pg = nearest(pred_pts, gt_pts)
    d_gp, _ = nearest(gt_pts, pred_pts)
    allm = distance_summary(d_pg, d_gp)
    wing_gt = gt_part == part_id
    if not wing_gt.any():
        raise ValueError(f"no ground-truth point carries part label {part_id}")
    wing_pred = gt_part[i_pg] == part_id
    wing = distance_summary(d_pg[wing_pred], d_gp[wing_gt])
    out = {k: allm[k] / scale for k in ("chamfer", "hd95", "hd", "accuracy", "completeness_distance")}
    out.update({f"{k}_m": allm[k] for k in ("chamfer", "hd95", "hd")})
    out.update(fscore(d_pg, d_gp, threshold))
    out.update({f"wing_{k}": wing[k] / scale for k in ("chamfer", "hd95", "hd")})
    out["wing_completeness"] = float(np.mean(d_gp[wing_gt] <= threshold))
    out["wing_n_pred_points"] = int(wing_pred.sum())
    out["wing_n_gt_points"] = int(wing_gt.sum())
    out["threshold"] = threshold / scale
    out["threshold_m"] = float(threshold)
    out["n_pred_points"], out["n_gt_points"] = int(len(d_pg)), int(len(d_gp))
    return out


def point_to_surface(mesh: trimesh.Trimesh, pts) -> tuple[np.ndarray, np.ndarray]:
    """(distance [M], nearest face index [M]) of each point of ``pts`` [M,3] to the surface of
    ``mesh`` (exact closest points on its triangles: open3d's ``RaycastingScene``)."""
    import open3d as o3d

    pts = _points("pts", pts) if len(pts) else np.zeros((0, 3), np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))  # fmt: skip
    q = o3d.core.Tensor(np.asarray(pts, np.float32).reshape(-1, 3))
    ans = scene.compute_closest_points(q)
    closest = ans["points"].numpy().astype(np.float64)
    return np.linalg.norm(closest - np.asarray(pts, np.float64).reshape(-1, 3), axis=1), ans["primitive_ids"].numpy().astype(np.int64)
