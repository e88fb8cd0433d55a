"""The captures' own points (splatrl.gs.sfm): COLMAP's features, matching and point triangulator
at known poses, on ray-traced 128 px views of the default target; the pair selection; the cloud's
files."""

import json

import numpy as np
import pytest

from splatrl.config import default_config
from splatrl.gs.sfm import (SFM_POINTS_FILE, SFM_REPORT_FILE, ImageSet, SfMConfig, capture_points, read_points,
                            select_pairs, write_points)

pytest.importorskip("pycolmap")


def _split(folder, target, dirs, sun):
    """A train split of ``dirs`` (unit view directions) under one Sun, as the dataset writes it."""
    from splatrl.render.camera import look_at
    from splatrl.render.dataset import DatasetConfig, load_views, write_split
    from splatrl.render.raytrace import GroundTruthRenderer

    cfg = default_config()
    dcfg = DatasetConfig.from_dict(cfg["dataset"])
    frames = []
    for d in dirs:
        vm, K = look_at(d, dcfg.camera_distance_m, float(target.radius), dcfg.width, dcfg.height)
        frames.append({"viewmat": vm, "K": K, "view_dir": d, "sun_dir": list(sun), "true_anomaly": 0.0,
                       "eclipse": False, "context": 0, "in_cone": False})  # fmt: skip
    renderer = GroundTruthRenderer(target, cfg["render"]["shininess"], cfg["render"]["shadow_bias"])
    folder.mkdir(parents=True)
    write_split(folder, "train", frames, renderer, dcfg)
    return ImageSet.of_split(folder, load_views(folder, "train"))


def _ring(axis, angle_deg, n, phase=0.0):
    """``n`` unit directions ``angle_deg`` around ``axis``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    a, t = np.radians(angle_deg), phase + 2 * np.pi * np.arange(n) / n
    return [np.cos(a) * axis + np.sin(a) * (np.cos(x) * u + np.sin(x) * w) for x in t]


@pytest.fixture(scope="module")
def scene(tmp_path_factory, target):
    root = tmp_path_factory.mktemp("sfm")
    axis, sun = np.array([0.3, -0.4, 0.87]), np.array([0.3, -0.4, 0.87]) / np.linalg.norm([0.3, -0.4, 0.87])
    coarse = _split(root / "coarse", target, _ring(axis, 12.0, 8), sun)
    caps = _split(root / "caps", target, [axis / np.linalg.norm(axis), *_ring(axis, 6.0, 5, 0.3)], sun)
    return coarse, caps


def test_pairs_are_the_close_views_only():
    caps = np.array([[0.0, 0.0, 1.0], [0.0, np.sin(0.2), np.cos(0.2)], [1.0, 0.0, 0.0]])
    coarse = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [np.sin(0.1), 0.0, np.cos(0.1)]])
    cap, near = select_pairs(caps, coarse, 30.0, 2)
    assert cap == [(0, 1)]  # 11.5 deg apart; the third is 90 deg from both
    assert near == [(0, 0), (0, 2), (1, 0), (1, 2)]  # the third capture: nothing within 30 deg
    assert select_pairs(caps, coarse, 30.0, 0)[1] == []
    with pytest.raises(ValueError, match="max_pair_angle_deg"):
        SfMConfig.from_dict({"max_pair_angle_deg": 0.0})
    with pytest.raises(ValueError, match="unknown"):
        SfMConfig.from_dict({"max_pair_angle": 10.0})


@pytest.mark.slow
def test_points_lie_on_the_target_and_a_rerun_gives_the_same(scene, target, tmp_path):
    coarse, caps = scene
    cfg = SfMConfig()
    a = capture_points(coarse, [caps], cfg)
    b = capture_points(coarse, [caps], cfg, work=tmp_path / "work")
    assert a.report["n_points"] > 10, a.report
    assert np.array_equal(a.points, b.points) and np.array_equal(a.colors, b.colors)
    from splatrl.recon.metrics import point_to_surface

    dist, _ = point_to_surface(target.mesh, a.points)
    # on the surface to a few pixel footprints (0.01 D is one): views 6-12 deg apart at 20 m place a
    # point along its ray to ~1 px / sin(baseline); points spread in the target's sphere lie ~0.1 D off
    assert np.median(dist) < 0.03 * target.span
    assert (a.track_lengths >= 2).all() and (a.errors <= cfg.max_reproj_error_px).all()
    bound = a.report["framing_radius_m"]
    assert bound == pytest.approx(1.05 * target.radius, rel=0.02) and (np.linalg.norm(a.points, axis=1) <= bound).all()
    assert np.allclose(np.linalg.norm(a.dirs, axis=1), 1.0, atol=1e-5)
    assert a.report["n_capture_images"] == 6 and 0 < a.report["n_verified_pairs"] <= a.report["n_pairs"]
    write_points(tmp_path, a)
    assert np.allclose(read_points(tmp_path / SFM_POINTS_FILE), a.points, atol=1e-5)
    report = json.loads((tmp_path / SFM_REPORT_FILE).read_text())
    assert report["n_points"] == len(a.points) and "seconds" not in report  # a rerun writes the same bytes
    (tmp_path / "again").mkdir()
    write_points(tmp_path / "again", b)
    for name in (SFM_POINTS_FILE, SFM_REPORT_FILE):
        assert (tmp_path / name).read_bytes() == (tmp_path / "again" / name).read_bytes()


@pytest.mark.slow
def test_a_dark_capture_set_hands_over_nothing(tmp_path, target, scene):
    coarse, _ = scene
    axis = np.array([0.3, -0.4, 0.87])
    dark = _split(tmp_path / "dark", target, [axis / np.linalg.norm(axis), *_ring(axis, 6.0, 3)], -axis / np.linalg.norm(axis))
    out = capture_points(coarse, [dark], SfMConfig())
    assert out.report["keypoints_per_capture"]["zero"] == 4 and out.report["n_points"] == 0
    assert out.report["n_verified_pairs"] == 0
