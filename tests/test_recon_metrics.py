"""Surface metrics (eqs. 16–18, F-score, part restrictions) against shapes with known answers."""

import numpy as np
import pytest
import trimesh

from splatrl.recon.metrics import distance_summary, evaluate_surface, fscore, sample_surface, surface_distances
from splatrl.render.camera import fibonacci_sphere


def test_concentric_spheres_give_the_radius_difference():
    """Dense points on spheres of radius 1 and 1.25 (different lattices): every nearest-neighbour
    distance is 0.25 up to the lattice spacing, so Chamfer, HD95 and HD all equal it."""
    inner = fibonacci_sphere(20000)
    outer = 1.25 * fibonacci_sphere(15000)
    d = surface_distances(inner, outer)
    for k in ("chamfer", "hd95", "hd"):
        assert d[k] == pytest.approx(0.25, abs=3e-3), k
    assert d["hd"] >= d["hd95"] >= 0.25 - 1e-9  # no point is closer than the radius difference


def test_shifted_sparse_copy_gives_the_shift():
    """A grid (spacing 1) against its copy shifted by 0.1: every directed distance is exactly 0.1."""
    g = np.stack(np.meshgrid(*[np.arange(5.0)] * 3), -1).reshape(-1, 3)
    d = surface_distances(g, g + np.array([0.06, 0.0, 0.08]))
    assert d["chamfer"] == pytest.approx(0.1)
    assert d["hd95"] == pytest.approx(0.1)
    assert d["hd"] == pytest.approx(0.1)


def test_chamfer_is_half_the_sum_of_directed_means_and_hd_over_the_union():
    """Prediction = half of a line of points: pred→gt distances are 0, gt→pred grow linearly."""
    gt = np.stack([np.arange(100.0), np.zeros(100), np.zeros(100)], 1)
    pred = gt[:50]
    d = surface_distances(pred, gt)
    gt_to_pred = np.maximum(np.arange(100.0) - 49, 0)
    assert d["chamfer"] == pytest.approx(0.5 * (0.0 + gt_to_pred.mean()))
    assert d["hd"] == pytest.approx(50.0)
    assert d["hd95"] == pytest.approx(np.percentile(np.concatenate([np.zeros(50), gt_to_pred]), 95))
    assert d["accuracy"] == 0.0 and d["completeness_distance"] == pytest.approx(gt_to_pred.mean())


def test_fscore_counts_points_within_the_threshold():
    f = fscore(np.array([0.0, 0.1, 0.3, 0.5]), np.array([0.0, 0.05, 0.4]), threshold=0.2)
    assert f["precision"] == pytest.approx(0.5)
    assert f["recall"] == pytest.approx(2 / 3)
    assert f["fscore"] == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))
    assert fscore(np.array([1.0]), np.array([1.0]), 0.5)["fscore"] == 0.0


def test_empty_set_takes_the_other_term():
    s = distance_summary(np.array([]), np.array([0.2, 0.4]))
    assert s["chamfer"] == pytest.approx(0.3) and s["hd"] == pytest.approx(0.4)


def test_bad_points_are_rejected_by_name():
    with pytest.raises(ValueError, match=r"src must be a non-empty \[N,3\]"):
        surface_distances(np.zeros((0, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="dst holds non-finite"):
        surface_distances(np.zeros((4, 3)), np.full((4, 3), np.nan))


def test_evaluate_surface_restricts_to_the_wing_and_normalizes():
    """Ground truth = two unit squares (labels 0 and 1) 2 apart along x; the prediction holds only
    square 0, shifted 0.01 off its plane: the part-1 ('wing') completeness is 0 and its Chamfer is
    its completeness distance, while overall precision is 1."""
    rng = np.random.default_rng(0)
    sq = np.c_[np.zeros(4000), rng.uniform(0, 1, (4000, 2))]
    gt = np.concatenate([sq, sq + [2.0, 0, 0]])
    labels = np.r_[np.zeros(4000, int), np.ones(4000, int)]
    pred = sq[:3000] + [0.01, 0, 0]
    span = 2.0
    m = evaluate_surface(pred, gt, labels, part_id=1, threshold=0.05, scale=span)
    assert m["precision"] == 1.0
    assert m["recall"] == pytest.approx(0.5, abs=0.01)
    assert m["wing_completeness"] == 0.0
    assert m["wing_n_pred_points"] == 0
    assert m["wing_chamfer"] == pytest.approx(m["wing_hd"], rel=0.1)  # every wing point is ~2 m away
    assert 1.9 / span < m["wing_chamfer"] < 2.2 / span
    assert m["chamfer"] == pytest.approx(m["chamfer_m"] / span)
    assert m["threshold"] == pytest.approx(0.05 / span)
    with pytest.raises(ValueError, match="part label 7"):
        evaluate_surface(pred, gt, labels, part_id=7, threshold=0.05, scale=span)


def test_sample_surface_is_seeded_and_area_uniform():
    box = trimesh.creation.box(extents=[1.0, 2.0, 4.0])
    a, fa = sample_surface(box, 5000, seed=3)
    b, _ = sample_surface(box, 5000, seed=3)
    np.testing.assert_array_equal(a, b)
    # the two 2x4 faces hold 16 of the 28 m² of surface
    on_x = np.isclose(np.abs(a[:, 0]), 0.5)
    assert on_x.mean() == pytest.approx(16 / 28, abs=0.02)
    with pytest.raises(ValueError, match="empty mesh"):
        sample_surface(trimesh.Trimesh(), 10, 0)
