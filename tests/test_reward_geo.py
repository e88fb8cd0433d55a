"""The geometric error grid (splatrl.reward.geo): wrong pixels, the reward map, the grid rows, and
a reward model fitted to it (stage reward_model, variant field "geometry")."""

import json

import numpy as np
import pandas as pd
import pytest

from splatrl.config import deep_update, default_config
from splatrl.reward.geo import GEO_COLUMNS, GEO_GRID_FILE, GeoGrid, geo_reward, wrong_pixels
from splatrl.reward.model import REWARD_MAP_FILE, SunSHRewardMap
from splatrl.stages.reward_model import run as run_reward_model
from test_reward_stage import _contexts, _write_grid


def test_wrong_pixels_are_missing_or_misplaced_target_pixels():
    gt_mask = np.array([[1, 1, 1, 0]], bool)
    gt_depth = np.array([[10.0, 10.0, 10.0, 0.0]])
    gs_depth = np.array([[10.01, 10.5, 10.0, 3.0]])
    gs_alpha = np.array([[0.9, 0.9, 0.2, 0.9]])
    # pixel 0 within the tolerance, 1 too far, 2 too transparent, 3 background (never wrong)
    assert wrong_pixels(gs_depth, gs_alpha, gt_depth, gt_mask, 0.05, 0.5).tolist() == [[False, True, True, False]]
    with pytest.raises(ValueError, match="one shape"):
        wrong_pixels(gs_depth[:, :3], gs_alpha, gt_depth, gt_mask, 0.05, 0.5)


def test_geo_reward_is_eq10_shaped():
    np.testing.assert_allclose(geo_reward([0.0, 0.1, 0.25, 0.6], 0.0, 0.5), [0.0, 0.2, 0.5, 1.0])
    np.testing.assert_allclose(geo_reward([0.05, 0.1], 0.1, 0.2), [0.0, 0.0])
    with pytest.raises(ValueError, match="error_high > error_low"):
        geo_reward(0.1, 0.3, 0.3)


def test_grid_rows_count_lit_and_wrong_pixels_per_sun():
    views = np.array([[0, 0, 1.0], [1.0, 0, 0]])
    wrong = [np.array([[1, 1, 0, 0]], bool), np.zeros((1, 4), bool)]
    g = GeoGrid(wrong, views, 0.0, 0.5)
    ctx = [{"index": i, "true_anomaly": 0.1 * i, "sun_dir": [1.0, 0, 0], "eclipse": i == 1} for i in range(2)]
    g.add(ctx[0], 1, {"mask": np.array([[1, 1, 1, 1]], bool), "lit": np.array([[1, 1, 0, 0]], bool)})
    g.add(ctx[0], 0, {"mask": np.array([[1, 1, 1, 1]], bool), "lit": np.array([[0, 1, 1, 0]], bool)})
    g.add_eclipse(ctx[1], 0)
    t = g.table()
    assert list(t.columns) == GEO_COLUMNS and list(zip(t["context"], t["view"])) == [(0, 0), (0, 1), (1, 0)]
    r0 = t.iloc[0]
    assert (r0.target_px, r0.lit_px, r0.wrong_px, r0.lit_wrong_px) == (4, 2, 2, 1)
    assert r0.error == 0.25 and r0.reward == 0.5  # 1 of 4 target pixels lit and wrong
    assert t.iloc[1].error == 0.0 and np.isnan(t.iloc[2].error) and t.iloc[2].reward == 0.0
    with pytest.raises(ValueError, match="no target pixel"):
        g.add(ctx[0], 1, {"mask": np.zeros((1, 4), bool), "lit": np.zeros((1, 4), bool)})


def test_a_reward_model_fits_the_geometric_grid(tmp_path, without_figure_files):
    """A geo grid whose error grows towards +z: the reward_model stage with variant field
    "geometry" reads geo_grid.csv (not psnr_grid.csv), says so, and its map follows the field."""
    folder = _write_grid(tmp_path / "grid", n_ctx=12, n_views=60)
    psnr = pd.read_csv(folder / "psnr_grid.csv")
    lit = ~psnr["eclipse"].astype(bool)
    error = np.where(lit, 0.5 * np.clip(psnr["view_z"], 0, 1), np.nan)
    geo = psnr[["context", "true_anomaly", "eclipse", "sun_x", "sun_y", "sun_z", "view", "view_x", "view_y", "view_z"]]
    geo = geo.assign(target_px=100, lit_px=50, wrong_px=50, lit_wrong_px=np.nan_to_num(error * 100).astype(int),
                     error=error, reward=np.where(lit, geo_reward(np.nan_to_num(error), 0.0, 0.5), 0.0))  # fmt: skip
    geo.to_csv(folder / GEO_GRID_FILE, index=False)
    out = tmp_path / "out"
    out.mkdir()
    cfg = deep_update(default_config(), {"reward_model": {"epochs": 300, "val_contexts": [0, 3, 6]}, "seed": 1,
                                         "variant": {"field": "geometry"}})  # fmt: skip
    run_reward_model(cfg, {"psnr_grid": folder}, out)
    assert json.loads((out / "fit_report.json").read_text())["field"] == "geometry"
    m = SunSHRewardMap.load(out / REWARD_MAP_FILE)
    s = np.asarray([c["sun_dir"] for c in _contexts(12) if not c["eclipse"]][:1] * 2)
    up, side = m.reward(s, np.array([[0, 0, 1.0], [1.0, 0, 0]]))
    assert up > 0.6 > 0.2 > side  # the fitted map follows the geometric field: high towards +z, low to the side
    with pytest.raises(ValueError, match="field must be one of"):
        run_reward_model({**cfg, "variant": {"field": "depth"}}, {"psnr_grid": folder}, out)
