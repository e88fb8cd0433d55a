import json

import numpy as np
import pytest

from splatrl.config import deep_update, default_config
from splatrl.render.dataset import (
    DatasetConfig,
    build_frames,
    concat_views,
    cone_half_angle,
    load_views,
    sun_contexts,
    view_geometry,
)
from splatrl.orbit import OrbitConfig
from splatrl.stages.dataset import run as run_dataset
from splatrl.stages.target import run as run_target
from splatrl.target import load_target
from conftest import assert_figure

AXIS = np.array([0.0, 0.0, 1.0])


def test_cone_half_angle_covers_the_fraction():
    assert np.degrees(cone_half_angle(5 / 6)) == pytest.approx(131.81, abs=0.01)
    assert cone_half_angle(0.0) == 0.0
    assert cone_half_angle(0.5) == pytest.approx(np.pi / 2)


def test_sun_contexts_in_plane_and_eclipse_flags():
    ctx = sun_contexts(24, OrbitConfig.default())
    s = np.array([c["sun_dir"] for c in ctx])
    np.testing.assert_allclose(s[:, 2], 0.0, atol=1e-12)  # in the orbital plane
    steps = np.degrees(np.diff([c["true_anomaly"] for c in ctx]))
    np.testing.assert_allclose(steps, 15.0)
    n_ecl = sum(c["eclipse"] for c in ctx)
    assert n_ecl == 9  # 140.4 deg of shadow arc at 400 km -> contexts 8..16
    assert [c["index"] for c in ctx if c["eclipse"]] == list(range(8, 17))


@pytest.mark.parametrize("fraction", [5 / 6, 0.3])
def test_training_views_avoid_the_cone_and_eclipse(fraction):
    cfg = DatasetConfig.default(n_train=300, withheld_fraction=fraction, n_eval_per_context=6)
    contexts, train, evals = build_frames(cfg, OrbitConfig.default(), 0.94, AXIS, seed=3)
    theta = cone_half_angle(fraction)
    v = np.array([f["view_dir"] for f in train])
    ang = np.arccos(np.clip(v @ AXIS, -1, 1))
    assert len(train) == 300
    assert (ang >= theta - 1e-9).all()
    assert not any(f["eclipse"] for f in train) and not any(f["in_cone"] for f in train)
    # Spread: views use all lit contexts evenly.
    counts = np.bincount([f["context"] for f in train], minlength=24)
    lit = [c["index"] for c in contexts if not c["eclipse"]]
    assert counts[lit].min() >= 300 // len(lit) and counts.sum() == 300
    # The evaluation set covers the full sphere, so most of it lies inside a large cone.
    ev = np.array([f["view_dir"] for f in evals])
    frac_in = np.mean(np.arccos(np.clip(ev @ AXIS, -1, 1)) < theta)
    assert abs(frac_in - fraction) < 0.15


def test_eval_set_does_not_depend_on_withheld_fraction_or_seed():
    a = build_frames(DatasetConfig.default(withheld_fraction=5 / 6), OrbitConfig.default(), 0.94, AXIS, seed=0)[2]
    b = build_frames(DatasetConfig.default(withheld_fraction=0.0), OrbitConfig.default(), 0.94, AXIS, seed=9)[2]
    np.testing.assert_array_equal([f["view_dir"] for f in a], [f["view_dir"] for f in b])
    assert sum(f["in_cone"] for f in b) == 0


def test_zero_fraction_gives_a_complete_dataset():
    cfg = DatasetConfig.default(n_train=600, withheld_fraction=0.0)
    _, train, _ = build_frames(cfg, OrbitConfig.default(), 0.94, AXIS, 1)
    v = np.array([f["view_dir"] for f in train])
    assert (v[:, 2] > 0.7).sum() > 50  # views near the +z wing exist


def test_bad_fraction_rejected():
    with pytest.raises(ValueError, match="withheld_fraction"):
        DatasetConfig.default(withheld_fraction=1.0)


def test_dataset_stage_writes_images_and_cameras(tmp_path):
    (tmp_path / "t").mkdir()
    (tmp_path / "d").mkdir()
    base = default_config()
    run_target(base, {}, tmp_path / "t")
    cfg = deep_update(base, {
        "dataset": {"n_sun_contexts": 6, "n_train": 20, "width": 32, "height": 32, "n_eval_per_context": 2},
        "seed": 0,
    })
    run_dataset(cfg, {"target": tmp_path / "t"}, tmp_path / "d")
    meta = json.loads((tmp_path / "d" / "meta.json").read_text())
    assert meta["n_train"] == 20 and meta["n_train_in_cone"] == 0
    v = load_views(tmp_path / "d", "train")
    e = load_views(tmp_path / "d", "eval")
    assert v.images.shape == (20, 32, 32, 3) and v.viewmats.shape == (20, 4, 4)
    assert v.images.max() > 0.2 and (v.images[~v.masks] == 0).all()
    assert len(e) == 2 * sum(not c["eclipse"] for c in meta["sun_contexts"])
    # Cameras are consistent: the camera centre lies along the stored view direction.
    c = -np.einsum("nji,nj->ni", v.viewmats[:, :3, :3], v.viewmats[:, :3, 3])
    np.testing.assert_allclose(c / np.linalg.norm(c, axis=1, keepdims=True), v.view_dirs, atol=1e-5)
    # The JSON-only reader gives the same geometry as the full loader.
    dirs, suns, ecl = view_geometry(tmp_path / "d", "train")
    np.testing.assert_allclose(dirs, v.view_dirs, atol=1e-6)
    np.testing.assert_allclose(suns, v.sun_dirs, atol=1e-6)
    np.testing.assert_array_equal(ecl, v.eclipse)
    both = concat_views(v, e)
    assert len(both) == len(v) + len(e)
    assert_figure(tmp_path / "d" / "fig2_orbit_contexts.png", pdf=False)
    with pytest.raises(ValueError, match="split"):
        load_views(tmp_path / "d", "test")
