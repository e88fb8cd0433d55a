"""Stages psnr_grid and reward_model on small inputs (a few seconds each)."""

import json

import numpy as np
import pandas as pd
import pytest
from conftest import assert_figure

from splatrl.config import deep_update, default_config
from splatrl.orbit import in_eclipse, sun_direction_body
from splatrl.render.camera import fibonacci_sphere
from splatrl.reward.model import SunSHRewardMap, eclipse_sun_x
from splatrl.reward.geo import GEO_COLUMNS, GEO_GRID_FILE
from splatrl.reward.psnr import GRID_COLUMNS, psnr_reward
from splatrl.reward.evaluate import GRID_META_FILE, grid_eclipse_gate, load_psnr_grid, split_grid
from splatrl.stages.psnr_grid import run as run_psnr_grid
from splatrl.reward.model import REWARD_MAP_FILE as MODEL_FILE
from splatrl.stages.reward_model import run as run_reward_model
from splatrl.target import load_target

ALTITUDE = 400e3


def _contexts(n: int):
    nu = 2 * np.pi * np.arange(n) / n
    s, e = sun_direction_body(nu, 0.0, 0.0), in_eclipse(nu, ALTITUDE, 0.0, 0.0)
    return [{"index": i, "true_anomaly": float(nu[i]), "sun_dir": s[i].tolist(), "eclipse": bool(e[i])} for i in range(n)]


def _write_grid(folder, n_ctx: int = 24, n_views: int = 60):
    """A PSNR-grid folder whose PSNR depends on view and Sun: low towards +z and for back-lit views."""
    rows = []
    views = fibonacci_sphere(n_views)
    for c in _contexts(n_ctx):
        s = np.asarray(c["sun_dir"])
        for i, v in enumerate(views):
            p = 36.0 - 12.0 * np.exp(4.0 * (v[2] - 1.0)) - 8.0 * max(0.0, -float(s @ v))
            mse, p, r = (np.nan, np.nan, 0.0) if c["eclipse"] else (10 ** (-p / 10), p, psnr_reward(p, 20.0, 35.0))
            rows.append((c["index"], c["true_anomaly"], c["eclipse"], *s, i, *v, mse, p, r))
    folder.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows, columns=GRID_COLUMNS).to_csv(folder / "psnr_grid.csv", index=False)
    (folder / GRID_META_FILE).write_text(json.dumps({"orbit": {"altitude_m": ALTITUDE}}))
    return folder


def test_run_reward_model_writes_model_report_and_figures(tmp_path):
    grid = _write_grid(tmp_path / "grid", n_ctx=12)
    out = tmp_path / "out"
    out.mkdir()
    cfg = deep_update(default_config(), {"reward_model": {"epochs": 300, "val_contexts": [0, 3, 6]}, "seed": 1})
    run_reward_model(cfg, {"psnr_grid": grid}, out)
    report = json.loads((out / "fit_report.json").read_text())  # standard JSON: no NaN
    assert report["saved_model"] == "sun_mlp+gate" and report["val_contexts"] == [0, 3, 6]
    assert report["train_contexts"] == [1, 2, 4, 5, 7, 8, 9, 10, 11]
    table = pd.read_csv(out / "fit_report.csv")
    methods = {"sun_mlp", "static_sh", "nearest_context_sh", "linear_context_sh"}
    assert set(table["method"]) == methods | {m + "+gate" for m in methods}
    assert set(table["split"]) == {"train", "val"}
    assert set(table.loc[table.split == "train", "n"]) == {9 * 60} and set(table.loc[table.split == "val", "n"]) == {3 * 60}
    model = SunSHRewardMap.load(out / MODEL_FILE)
    grid_table = load_psnr_grid(grid)
    _, val = split_grid(grid_table, [0, 3, 6])
    s = val[["sun_x", "sun_y", "sun_z"]].to_numpy()
    v = val[["view_x", "view_y", "view_z"]].to_numpy()
    mse = np.mean((model.reward(s, v) - val["reward"].to_numpy()) ** 2)
    assert mse == pytest.approx(report["scores"]["sun_mlp+gate/val"]["mse"], rel=1e-9)
    assert report["scores"]["sun_mlp+gate/train"]["r2"] > 0.8
    assert json.loads((out / "metrics.json").read_text()) == {"epochs": 300, "saved_model": "sun_mlp+gate",
                                                              "scores": report["scores"]}  # fmt: skip
    # per context: every context of each split once per method, adding up to the split's scores
    per = pd.read_csv(out / "fit_report_per_context.csv")
    for (method, split), part in per.groupby(["method", "split"]):
        want = report["train_contexts"] if split == "train" else report["val_contexts"]
        assert sorted(part["context"]) == want, (method, split)
        total = report["scores"][f"{method}/{split}"]
        assert part["n"].sum() == total["n"] == 60 * len(want)
        assert (part["mse"] * part["n"]).sum() / part["n"].sum() == pytest.approx(total["mse"], rel=1e-4)
    assert set(per["method"]) == set(table["method"])
    for name in ("reward_polar_heldout.png", "reward_polar_all_contexts.png"):
        assert_figure(out / name, pdf=False)


def test_reward_model_checks_its_inputs(tmp_path):
    grid = _write_grid(tmp_path / "grid", n_ctx=8, n_views=10)
    table = load_psnr_grid(grid)
    assert grid_eclipse_gate(grid, table) == pytest.approx(eclipse_sun_x(ALTITUDE))
    with pytest.raises(ValueError, match=r"val_contexts \[30\]"):
        split_grid(table, [30])
    with pytest.raises(ValueError, match="no Sun context to train"):
        split_grid(table, list(range(8)))
    (grid / GRID_META_FILE).write_text(json.dumps({"orbit": {"altitude_m": 5000e3}}))
    with pytest.raises(ValueError, match="disagree"):
        grid_eclipse_gate(grid, table)
    with pytest.raises(Exception, match="reward_model"):
        run_reward_model({"reward_model": {"epochs": 10, "hidden_width": 8}}, {"psnr_grid": grid}, tmp_path)


def _grid_inputs(tmp_path, target):
    """(cfg, inputs) of a small psnr_grid job: a crude GS model of the target, a dataset record of 4
    Sun contexts (one in eclipse) at 32 x 24 px, 6 views, and the lattice's ground truth (stage
    lattice_gt run into ``tmp_path / "lattice_gt"``)."""
    import trimesh

    from splatrl.gs.model import GaussianModel
    from splatrl.stages.lattice_gt import run as run_lattice_gt
    from splatrl.target import save_target

    (tmp_path / "target").mkdir()
    save_target(target, tmp_path / "target")
    pts, faces = trimesh.sample.sample_surface(target.mesh, 1500, seed=0)
    gs = GaussianModel.from_points(pts, np.asarray(target.albedo)[faces], normals=target.mesh.face_normals[faces])
    (tmp_path / "gs").mkdir()
    gs.save(tmp_path / "gs" / "model.pt")
    (tmp_path / "dataset").mkdir()
    meta = {"sun_contexts": _contexts(4), "camera_distance": 10.0, "target_radius": float(target.radius),
            "width": 32, "height": 24, "orbit": {"altitude_m": ALTITUDE}}  # fmt: skip
    (tmp_path / "dataset" / "meta.json").write_text(json.dumps(meta))
    cfg = deep_update(default_config(), {"psnr_grid": {"n_views": 6}})
    inputs = {"gs": tmp_path / "gs", "target": tmp_path / "target", "dataset": tmp_path / "dataset",
              "lattice_gt": tmp_path / "lattice_gt"}  # fmt: skip
    inputs["lattice_gt"].mkdir()
    run_lattice_gt(cfg, {"target": inputs["target"], "dataset": inputs["dataset"]}, inputs["lattice_gt"])
    return cfg, inputs, meta


def test_run_psnr_grid_on_a_small_gs_model(tmp_path, target):
    """End to end on real components: a crude GS model of the target against the ray tracer."""
    cfg, inputs, meta = _grid_inputs(tmp_path, target)
    out = tmp_path / "out"
    out.mkdir()
    run_psnr_grid(cfg, inputs, out)
    table = load_psnr_grid(out)
    assert len(table) == 4 * 6
    lit = ~table["eclipse"]
    assert lit.sum() == 6 * sum(not c["eclipse"] for c in meta["sun_contexts"]) > 0
    assert table.loc[lit, "psnr"].between(5, 100).all()
    # eq. (10) written out: 1 at or below 20 dB, 0 at or above 35 dB, linear between
    np.testing.assert_allclose(table.loc[lit, "reward"], np.clip((35.0 - table.loc[lit, "psnr"].to_numpy()) / 15.0, 0, 1))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n_rendered"] == lit.sum() and metrics["width"] == 32 and metrics["height"] == 24
    assert json.loads((out / GRID_META_FILE).read_text())["orbit"]["altitude_m"] == ALTITUDE
    # the geometric grid, from the same ground-truth renders: one row per (context, view)
    geo = pd.read_csv(out / GEO_GRID_FILE)
    assert list(geo.columns) == GEO_COLUMNS and len(geo) == len(table)
    assert (geo[["context", "view"]].to_numpy() == table[["context", "view"]].to_numpy()).all()
    glit = ~geo["eclipse"].astype(bool)
    assert geo.loc[~glit, "error"].isna().all() and (geo.loc[~glit, "reward"] == 0).all()
    e = geo.loc[glit, "error"]
    assert e.between(0, 1).all() and (geo.loc[glit, "lit_wrong_px"] <= geo.loc[glit, ["lit_px", "wrong_px"]].min(axis=1)).all()
    np.testing.assert_allclose(e, geo.loc[glit, "lit_wrong_px"] / geo.loc[glit, "target_px"])
    np.testing.assert_allclose(geo.loc[glit, "reward"], np.clip(e / 0.5, 0, 1))  # default bounds 0 and 0.5
    # W depends on the view only: every context sees the same wrong pixels of a view
    assert (geo.groupby("view")["wrong_px"].nunique() == 1).all() and geo["wrong_px"].sum() > 0
    assert geo.loc[glit, "lit_px"].sum() > 0 and metrics["mean_geo_error"] == pytest.approx(e.mean())


@pytest.mark.parametrize("measure", ["image", "target"])
def test_grids_from_the_stored_ground_truth_equal_those_traced_afresh(tmp_path, target, monkeypatch, measure):
    """psnr_grid.csv and geo_grid.csv byte for byte as before the lattice's ground truth was stored
    and the GS renders batched: each pair ray traced when the grid reaches it, the ground-truth
    depth by gt_depth_maps, every GS render through GaussianModel.render."""
    import functools

    from splatrl.gs.infer import Renderer
    from splatrl.recon.tsdf import gt_depth_maps
    from splatrl.render import GroundTruthRenderer
    from splatrl.render.camera import look_at
    from splatrl.stages import psnr_grid as stage

    cfg, inputs, meta = _grid_inputs(tmp_path, target)
    cfg = deep_update(cfg, {"psnr_grid": {"measure": measure}})
    target = load_target(inputs["target"])  # as the stages read it (float32 vertices)
    (tmp_path / "stored").mkdir()
    run_psnr_grid(cfg, inputs, tmp_path / "stored")
    gt = GroundTruthRenderer(target, **cfg["render"])
    camera = functools.partial(look_at, distance=10.0, radius=float(target.radius), width=32, height=24)
    cams = [camera(v) for v in fibonacci_sphere(6)]
    suns = {c["index"]: np.asarray(c["sun_dir"], dtype=np.float64) for c in meta["sun_contexts"]}

    class Traced:  # the ground truth as the grid made it before: traced pair by pair
        def __init__(self, folder):
            self.depth = gt_depth_maps(target, np.stack([c[0] for c in cams]), np.stack([c[1] for c in cams]), 32, 24)

        def check(self, *args):
            pass

        def render(self, context, view):
            o = gt.render(*cams[view], 32, 24, suns[context])
            return {"rgb": o["rgb"], "mask": o["mask"], "lit": o["lit"]}

    monkeypatch.setattr(stage, "LatticeGT", Traced)
    monkeypatch.setattr(Renderer, "fast_path", False)
    (tmp_path / "traced").mkdir()
    run_psnr_grid(cfg, inputs, tmp_path / "traced")
    for name in ("psnr_grid.csv", GEO_GRID_FILE, "metrics.json"):
        assert (tmp_path / "stored" / name).read_bytes() == (tmp_path / "traced" / name).read_bytes(), name


def test_stored_lattice_is_what_the_ray_tracer_gives(tmp_path, target):
    from splatrl.core.stagefiles import StageFileError
    from splatrl.recon.tsdf import gt_depth_maps
    from splatrl.render import GroundTruthRenderer
    from splatrl.reward.lattice import LATTICE_FILE, LatticeGT, lattice_cameras, lit_contexts

    cfg, inputs, meta = _grid_inputs(tmp_path, target)
    target = load_target(inputs["target"])  # as the stage reads it
    lattice = LatticeGT(inputs["lattice_gt"])
    views, camera = lattice_cameras(meta, 6, 32, 24)
    lit = lit_contexts(meta)
    assert 0 < len(lit) < 4 and lattice.contexts.tolist() == [c["index"] for c in lit]
    lattice.check(lit, views, 32, 24)
    with pytest.raises(ValueError, match="another lattice"):
        lattice.check(lit, views, 32, 32)
    with pytest.raises(ValueError, match="another lattice"):
        lattice.check(lit[:1], views, 32, 24)
    gt = GroundTruthRenderer(target, **cfg["render"])
    cams = [camera(v) for v in views]
    for c in lit:
        for vi, (vm, K) in enumerate(cams):
            o, s = gt.render(vm, K, 32, 24, np.asarray(c["sun_dir"])), lattice.render(c["index"], vi)
            for k in ("rgb", "mask", "lit"):
                assert s[k].dtype == o[k].dtype and np.array_equal(s[k], o[k]), (c["index"], vi, k)
    assert lattice.lit.any() and lattice.mask.any()
    depth = gt_depth_maps(target, np.stack([c[0] for c in cams]), np.stack([c[1] for c in cams]), 32, 24)
    assert lattice.depth.dtype == depth.dtype and np.array_equal(lattice.depth, depth)
    path = inputs["lattice_gt"] / LATTICE_FILE
    path.write_bytes(path.read_bytes()[:1000])  # truncated
    with pytest.raises(StageFileError, match="lattice_gt"):
        LatticeGT(inputs["lattice_gt"])
