"""The analysis behind the figures and the controls, called directly: ΔPSNR per view
(splatrl.reward.psnr_change), what a rollout's captures show (splatrl.rl.rollouts) and the
controls' capture choice (splatrl.rl.controls). Expected values are computed here with numpy on
the synthetic fixture's raw tables."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from rollout_fixture import N_VIEWS, coarse_views, write_dataset_meta, write_psnr_grid, write_rollout
from splatrl.env.config import CoverageConfig
from splatrl.orbit.config import OrbitConfig
from splatrl.reward.psnr_change import (delta_psnr, in_cone, lit_contexts, mean_psnr_per_view, per_view_mean,
                                        psnr_change_summary)
from splatrl.rl.captures import CAPTURE_COLUMNS, compare_capture_sets, waypoint_coverage
from splatrl.rl.controls import control_captures
from splatrl.rl.rollouts import Rollout, best_capture, load_rollout, read_table, rollout_summary, waypoint_classes


@pytest.fixture(scope="module")
def grids(tmp_path_factory):
    root = tmp_path_factory.mktemp("grids")
    return {"coarse": write_psnr_grid(root / "c", 0.0, seed=1), "model": write_psnr_grid(root / "m", 2.0, seed=2)}


def _lit_matrix(grid: pd.DataFrame, column: str = "psnr") -> np.ndarray:
    t = grid[~grid["eclipse"].astype(bool)].sort_values(["context", "view"])
    return t[column].to_numpy(float).reshape(-1, N_VIEWS)


def test_delta_psnr_is_the_lit_difference_per_context_and_view(grids):
    d = delta_psnr(grids["model"], grids["coarse"], "model")
    expect = _lit_matrix(grids["model"]) - _lit_matrix(grids["coarse"])
    assert list(d.columns) == ["context", "view", "view_x", "view_y", "view_z", "sun_x", "sun_y", "sun_z", "dpsnr"]
    assert np.allclose(d["dpsnr"].to_numpy().reshape(-1, N_VIEWS), expect)
    lit = sorted(set(grids["coarse"].loc[~grids["coarse"]["eclipse"], "context"]))
    assert lit_contexts(d) == lit
    dirs, mean = per_view_mean(d, "dpsnr")
    assert dirs.shape == (N_VIEWS, 3) and np.allclose(mean, expect.mean(axis=0))
    dirs, psnr = mean_psnr_per_view(grids["coarse"])
    assert np.allclose(psnr, _lit_matrix(grids["coarse"]).mean(axis=0))


def test_delta_psnr_refuses_grids_of_other_lattices(grids):
    moved = grids["model"].assign(view_x=grids["model"]["view_x"] + 1e-3)
    with pytest.raises(ValueError, match="different view lattices"):
        delta_psnr(moved, grids["coarse"], "moved")
    with pytest.raises(ValueError, match="different \\(context, view\\) pairs"):
        delta_psnr(grids["model"][grids["model"]["view"] > 0], grids["coarse"], "fewer")
    flipped = grids["model"].assign(eclipse=~grids["model"]["eclipse"].astype(bool))
    with pytest.raises(ValueError, match="disagree on eclipse"):
        delta_psnr(flipped, grids["coarse"], "flipped")
    with pytest.raises(ValueError, match="no lit Sun context"):
        mean_psnr_per_view(grids["coarse"].assign(eclipse=True))


def test_in_cone_includes_the_boundary():
    axis = [0.0, 0.0, 2.0]  # not unit: normalised
    t = np.radians(30.0)
    dirs = np.array([[0, 0, 1], [np.sin(t), 0, np.cos(t)], [np.sin(t + 1e-3), 0, np.cos(t + 1e-3)], [0, 0, -1]])
    assert in_cone(dirs, axis, 30.0).tolist() == [True, True, False, False]


def test_psnr_change_summary_against_numpy(grids):
    deltas = {"model": delta_psnr(grids["model"], grids["coarse"])}
    cone = (np.array([0.0, 0.0, 1.0]), 60.0)
    doc = psnr_change_summary(grids, deltas, cone)
    dirs, _ = mean_psnr_per_view(grids["coarse"])
    inside = dirs[:, 2] >= np.cos(np.radians(60.0)) - 1e-12
    coarse = _lit_matrix(grids["coarse"]).mean(axis=0)
    d = (_lit_matrix(grids["model"]) - _lit_matrix(grids["coarse"])).mean(axis=0)
    assert doc["coarse"]["mean_psnr_db_in_cone"] == pytest.approx(coarse[inside].mean())
    assert doc["coarse"]["mean_psnr_db_outside_cone"] == pytest.approx(coarse[~inside].mean())
    got = doc["model"]
    assert got["mean_delta_psnr_db_in_cone"] == pytest.approx(d[inside].mean())
    assert got["fraction_of_views_improved"] == pytest.approx((d > 0).mean())
    per_ctx = (_lit_matrix(grids["model"]) - _lit_matrix(grids["coarse"])).mean(axis=1)
    assert list(got["mean_delta_psnr_db_per_context"].values()) == pytest.approx(per_ctx.tolist())
    empty = psnr_change_summary(grids, deltas, (np.array([0.0, 0.0, 1.0]), 0.0))  # no view on the axis
    assert empty["coarse"]["mean_psnr_db_in_cone"] is None and empty["model"]["mean_delta_psnr_db_in_cone"] is None


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("rollouts")
    write_rollout(root / "r1", "splatrl", seed=2)
    write_rollout(root / "r2", "splatrl", seed=3)
    write_rollout(root / "ctl", "random", seed=4, dynamics=False)
    write_dataset_meta(root / "dataset")
    return root


def test_load_rollout_reads_the_capture_set_schema_and_names_what_is_missing(folders, tmp_path):
    r = load_rollout(folders / "r1", "r1")
    assert set(CAPTURE_COLUMNS) <= set(r.captures.columns) and r.captures["index"].is_monotonic_increasing
    assert r.trajectory is not None and load_rollout(folders / "ctl", "ctl", dynamics=False).trajectory is None
    assert r.image(0).shape[:2] == (16, 16)
    with pytest.raises(FileNotFoundError, match="not a finished rollout/control folder"):
        load_rollout(tmp_path, "empty")
    pd.DataFrame({"x": [1.0]}).to_csv(tmp_path / "t.csv", index=False)
    with pytest.raises(ValueError, match=r"t.csv: missing column\(s\) \['y'\]"):
        read_table(tmp_path / "t.csv", ["x", "y"])


def _with_waypoints(r: Rollout, initial, final) -> Rollout:
    n = len(initial)
    wp = pd.DataFrame({"x": np.zeros(n), "y": np.zeros(n), "z": np.ones(n), "initial": initial, "final": final})
    return Rollout(r.label, r.folder, r.captures, wp, r.trajectory, r.metrics)


def test_waypoint_classes_give_the_first_rollout_to_inspect_each(folders):
    r1, r2 = load_rollout(folders / "r1", "r1"), load_rollout(folders / "r2", "r2")
    a = _with_waypoints(r1, [1, 0, 0, 0, 0], [1, 1, 0, 0, 1])
    b = _with_waypoints(r2, [0, 0, 0, 0, 0], [1, 1, 1, 0, 0])  # its initial flags are ignored
    assert waypoint_classes([a]).tolist() == [1, 2, 0, 0, 2]
    assert waypoint_classes([a, b]).tolist() == [1, 2, 3, 0, 2]
    with pytest.raises(ValueError, match="has 4 waypoints"):
        waypoint_classes([a, _with_waypoints(r2, [0] * 4, [0] * 4)])
    with pytest.raises(ValueError, match=r"rollouts \['r2'\] were loaded without a coverage rule"):
        waypoint_classes([a, r2])


def test_waypoint_coverage_applies_the_rule_to_the_coarse_views_then_along_the_captures(folders):
    cfg = CoverageConfig(n_waypoints=50, view_angle_deg=40.0, sun_angle_deg=70.0)
    r = load_rollout(folders / "r1", "r1", coverage=(folders / "dataset", cfg))
    n = r.waypoints[["x", "y", "z"]].to_numpy()
    assert len(n) == 50 and np.allclose(np.linalg.norm(n, axis=1), 1.0)

    def rule(views, suns):
        return (views @ n.T >= np.cos(np.radians(40.0))) & (suns @ n.T >= np.cos(np.radians(70.0)))

    views, suns, eclipse = coarse_views()
    initial = rule(views[~eclipse], suns[~eclipse]).any(axis=0)  # eclipsed coarse views inspect nothing
    hits = rule(r.captures[["view_x", "view_y", "view_z"]].to_numpy(), r.captures[["sun_x", "sun_y", "sun_z"]].to_numpy())
    assert r.waypoints["initial"].astype(bool).tolist() == initial.tolist()
    assert r.waypoints["final"].astype(bool).tolist() == (initial | hits.any(axis=0)).tolist()
    # counted along the set: a capture's new waypoints are those no earlier view inspected
    before = initial.copy()
    for k, hit in enumerate(hits):
        assert r.captures["waypoints_new"].iloc[k] == (hit & ~before).sum()
        before |= hit
    assert r.captures["waypoints_new"].sum() == r.waypoints["final"].sum() - r.waypoints["initial"].sum() > 0
    # a looser Sun angle never inspects less; no capture, nothing beyond the coarse views
    loose, _ = waypoint_coverage(r.captures, folders / "dataset", CoverageConfig(n_waypoints=50, view_angle_deg=40.0,
                                                                                  sun_angle_deg=90.0))  # fmt: skip
    assert (loose["final"] >= r.waypoints["final"]).all() and loose["final"].sum() > r.waypoints["final"].sum()
    empty, new = waypoint_coverage(r.captures.iloc[:0], folders / "dataset", cfg)
    assert len(new) == 0 and empty["final"].tolist() == empty["initial"].tolist()
    summary, _ = compare_capture_sets({"r1": folders / "r1"}, [0.0, 0.0, 1.0], 30.0, folders / "dataset", cfg)
    assert summary.loc[0, "waypoints_final"] == pytest.approx(r.waypoints["final"].mean())


def test_best_capture_and_the_rollout_summary(folders):
    r = load_rollout(folders / "r1", "r1")
    lit = r.captures["lit_fraction"].to_numpy()
    assert best_capture(r) == int(np.argmax(lit))
    tied = r.captures.assign(lit_fraction=np.where(np.arange(len(lit)) < 2, 0.99, lit.clip(max=0.5)))
    assert best_capture(Rollout("t", r.folder, tied, r.waypoints, None, {})) == 0  # the first of a tie
    nan = r.captures.assign(lit_fraction=np.nan)
    assert best_capture(Rollout("n", r.folder, nan, r.waypoints, None, {})) is None
    doc = rollout_summary(r)
    assert "waypoints_final" not in doc  # loaded without a rule
    metrics = json.loads((folders / "r1" / "metrics.json").read_text())
    rng_m = np.linalg.norm(r.trajectory[["x", "y", "z"]].to_numpy(), axis=1)
    assert doc["best_image"] == r.captures["image"].iloc[int(np.argmax(lit))]
    assert doc["delta_v_used_mps"] == metrics["delta_v_used"] and doc["duration_s"] == metrics["duration_s"]
    assert (doc["range_min_m"], doc["range_max_m"]) == pytest.approx((rng_m.min(), rng_m.max()))
    rule = (folders / "dataset", CoverageConfig.default(n_waypoints=50))
    ctl = rollout_summary(load_rollout(folders / "ctl", "ctl", dynamics=False, coverage=rule))
    assert "range_min_m" not in ctl and ctl["n_captures"] == 31 and ctl["waypoints_final"] >= ctl["waypoints_initial"]


def test_control_captures_are_requests_of_either_kind():
    caps, extra = control_captures("random", 12, 20.0, seed=3, orbit=OrbitConfig.default())
    assert len(caps) == 12 and extra == {}
    assert caps["step"].tolist() == list(range(12)) and (caps["forced"] == 0).all() and (caps["delta_v_used"] == 0).all()
    v = caps[["view_x", "view_y", "view_z"]].to_numpy()
    assert (v @ v.T)[~np.eye(12, dtype=bool)].max() <= np.cos(np.radians(20.0)) + 1e-12
    from test_stats import synthetic_grid

    grid = synthetic_grid(n_views=80)
    caps, extra = control_captures("oracle", 8, 15.0, seed=0, grid=grid)
    assert "context" not in caps and len(caps) == 8 and caps["step"].tolist() == list(range(8))
    assert extra["mean_reward_seen"] == pytest.approx(caps["reward_seen"].mean())
    assert set(extra["contexts_used"]) <= set(grid.loc[~grid["eclipse"], "context"])
    with pytest.raises(ValueError, match="kind must be one of"):
        control_captures("greedy", 8, 15.0, seed=0)
