"""Stages mesh, metrics and table1 on small synthetic stage folders."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh
from conftest import assert_figure, no_figure_files

from splatrl.env.coverage import fibonacci_waypoints
from splatrl.recon.table import COLUMNS, PAPER_TABLE1, ROWS

MESH_CFG = {"n_views": 16, "width": 48, "height": 48, "depth": "median", "median_bins": 16, "alpha_threshold": 0.5,
            "voxel_size": 0.01, "truncation": 0.03, "min_views": 2}  # fmt: skip
METRICS_CFG = {"n_points": 5000, "fscore_threshold": 0.02, "withheld_part": "wing_pos"}
PSNR = {"psnr_in_cone": 21.5, "psnr_out_cone": 30.25, "psnr_pooled_in_cone": 20.0, "n_in_cone": 7}


@pytest.fixture(scope="module")
def folders(tmp_path_factory, target):
    """target/ (the default spacecraft), dataset/ (meta.json and one coarse training view's camera
    record, looking down the +z axis in sunlight) and gs/: a Gaussian model made of small opaque
    Gaussians on the target's surface, with a GS-stage metrics.json."""
    from splatrl.gs.model import GaussianModel
    from splatrl.recon.metrics import sample_surface
    from splatrl.target import save_target

    root = tmp_path_factory.mktemp("recon")
    (root / "target").mkdir()
    save_target(target, root / "target")
    (root / "dataset").mkdir()
    (root / "dataset" / "meta.json").write_text(json.dumps(
        {"camera_distance": 20.0, "target_radius": target.radius, "width": 48, "height": 48,
         "cone_axis": [0.0, 0.0, 1.0], "cone_half_angle_deg": 90.0}))  # fmt: skip
    (root / "dataset" / "transforms_train.json").write_text(json.dumps(
        {"frames": [{"view_dir": [0.0, 0.0, 1.0], "sun_dir": [0.0, 0.0, 1.0], "eclipse": False}]}))  # fmt: skip
    pts, _ = sample_surface(target.mesh, 6000, seed=5)
    model = GaussianModel.from_points(pts, np.full((len(pts), 3), 0.5), scales=np.full(len(pts), 0.012),
                                      opacity=0.95, sh_degree=0)  # fmt: skip
    (root / "gs").mkdir()
    model.save(root / "gs" / "model.pt")
    (root / "gs" / "metrics.json").write_text(json.dumps({**PSNR, "n_gaussians": len(pts), "train_time_s": 1.0}))
    return root


@pytest.fixture(scope="module")
def meshed(folders):
    from splatrl.stages import mesh

    out = {}
    for name, extra in (("floor", {}), ("gsmesh", {"gs": folders / "gs"})):
        o = folders / name
        o.mkdir()
        mesh.run({"mesh": MESH_CFG}, {"target": folders / "target", "dataset": folders / "dataset", **extra}, o)
        out[name] = o
    return out


def test_mesh_stage_outputs(meshed, target):
    for name, source in (("floor", "ground_truth"), ("gsmesh", "gs")):
        o = meshed[name]
        m = json.loads((o / "metrics.json").read_text())
        assert m["source"] == source and m["n_views"] == 16 and m["n_triangles"] > 1000
        assert m["voxel_size_m"] == pytest.approx(0.01 * 1.78, rel=1e-3)
        # mesh.ply is the mesh metrics.json describes, and it spans the target's bounding box: the
        # floor's within 2 voxels, the GS model's (blobs of 1.2 cm Gaussians) within 2 TSDF bands
        ply = trimesh.load(o / "mesh.ply", process=False)
        assert (len(ply.vertices), len(ply.faces)) == (m["n_vertices"], m["n_triangles"])
        assert ply.area == pytest.approx(m["surface_area_m2"], rel=1e-6)
        lo, hi = target.mesh.bounds
        margin = 2 * (m["voxel_size_m"] if source == "ground_truth" else m["truncation_m"])
        assert (ply.bounds[0] >= lo - margin).all() and (ply.bounds[1] <= hi + margin).all(), (ply.bounds, lo, hi)
        assert (ply.extents > 0.9 * (hi - lo)).all()
        assert "fuse_s" in json.loads((o / "timings.json").read_text())
        assert "fuse_s" not in m
        assert_figure(o / "fused_depth.png", 400, pdf=True)
    assert json.loads((meshed["gsmesh"] / "metrics.json").read_text())["depth_mode"] == "median"


def test_metrics_stage_scores_floor_and_gs_mesh(folders, meshed):
    from splatrl.stages import metrics

    docs = {}
    for name, extra in (("floor", {}), ("gsmesh", {"gs": folders / "gs"})):
        o = folders / f"metrics_{name}"
        o.mkdir()
        inputs = {"mesh": meshed[name], "target": folders / "target", "dataset": folders / "dataset", **extra}
        metrics.run({"metrics": METRICS_CFG, "seed": 0}, inputs, o)
        docs[name] = json.loads((o / "metrics.json").read_text())
        assert_figure(o / "mesh_distance.png", 600, pdf=True)
        # reruns give byte-identical results (the rerun's figure is not written)
        o2 = folders / f"metrics_{name}_again"
        o2.mkdir()
        with no_figure_files():
            metrics.run({"metrics": METRICS_CFG, "seed": 0}, inputs, o2)
        assert (o / "metrics.json").read_bytes() == (o2 / "metrics.json").read_bytes()
    floor, gs = docs["floor"], docs["gsmesh"]
    for k in ("chamfer", "hd95", "hd", "wing_chamfer", "wing_hd95", "wing_completeness", "fscore", "precision",
              "recall", "threshold", "chamfer_m"):  # fmt: skip
        assert k in floor and k in gs, k
    assert floor["chamfer"] < 0.01 and floor["fscore"] > 0.9 and floor["wing_completeness"] > 0.9
    assert floor["chamfer"] == pytest.approx(floor["chamfer_m"] / 1.78, rel=1e-3)
    assert floor["threshold"] == pytest.approx(0.02)
    assert "psnr_in_cone" not in floor
    # the GS model made of the surface's own points meshes close to it, less close than the floor
    assert floor["chamfer"] < gs["chamfer"] < 0.03
    assert gs["psnr_in_cone"] == PSNR["psnr_in_cone"] and gs["psnr_out_cone"] == PSNR["psnr_out_cone"]
    assert gs["n_in_cone"] == 7 and "train_time_s" not in gs and "n_gaussians" not in gs


def test_mesh_stage_rejects_truncation_below_voxel(folders, tmp_path):
    from splatrl.stages import mesh

    with pytest.raises(ValueError, match="mesh.truncation"):
        mesh.run({"mesh": {**MESH_CFG, "truncation": 0.005}}, {"target": folders / "target",
                 "dataset": folders / "dataset"}, tmp_path)  # fmt: skip


RULE = {"n_waypoints": 40, "view_angle_deg": 30.0, "sun_angle_deg": 60.0}


def _rule_hits(z: float, normals: np.ndarray) -> np.ndarray:
    """Waypoints the fixture's 31 views about ``z`` = ±1 (Sun behind the camera) inspect under RULE."""
    k = np.arange(31)
    view = np.stack([0.3 * np.cos(k), 0.3 * np.sin(k), np.full(31, z)], 1)
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    return ((view @ normals.T >= np.cos(np.radians(RULE["view_angle_deg"])))
            & (view @ normals.T >= np.cos(np.radians(RULE["sun_angle_deg"])))).any(axis=0)  # fmt: skip


def _table_inputs(folders, root: Path, chamfers: dict) -> dict:
    inputs = {"target": folders / "target", "dataset": folders / "dataset"}
    for key in ROWS:
        d = root / f"metrics_{key}"
        d.mkdir()
        c = chamfers[key]
        doc = {"chamfer": c, "hd95": 2 * c, "hd": 5 * c, "wing_chamfer": 3 * c, "wing_completeness": 0.5,
               "fscore": 0.7, **({} if key == "gt_floor" else PSNR)}  # fmt: skip
        (d / "metrics.json").write_text(json.dumps(doc))
        inputs[f"metrics_{key}"] = d
    from splatrl.stages.table1 import GS_ROWS

    for role in GS_ROWS.values():
        inputs[role] = folders / "gs"
    for role, n, dv in (("rollout_coverage", 31, 1.25), ("rollout_splatrl_1", 31, 0.5),
                        ("rollout_splatrl_2", 30, 0.25), ("rollout_splatrl_geo", 31, 0.75),
                        ("rollout_splatrl_fisher", 31, 0.6), ("control_random", 31, 0.0),
                        ("control_fisher_greedy", 31, 0.0)):  # fmt: skip
        d = root / role
        d.mkdir()
        (d / "metrics.json").write_text(json.dumps({"n_captures": n, "delta_v_used": dv, "budget": 31}))
        # Capture sets: the two Splat-RL sets look at the north cap (z > 0, inside the 90° cone),
        # coverage and the control at the south; brightness 0.1 · set number.
        z = 1.0 if "splatrl" in role else -1.0
        k = np.arange(n)
        view = np.stack([0.3 * np.cos(k), 0.3 * np.sin(k), np.full(n, z)], 1)
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        pd.DataFrame({"view_x": view[:, 0], "view_y": view[:, 1], "view_z": view[:, 2],
                      "sun_x": view[:, 0], "sun_y": view[:, 1], "sun_z": view[:, 2], "psnr_pre": 25.0,
                      "lit_fraction": 0.5, "mean_brightness": 0.1 * (len(inputs) % 7), "wing_fraction": 0.2,
                      "wing_lit_fraction": 0.4, "forced": 0}).to_csv(d / "captures.csv", index=False)  # fmt: skip
        inputs[role] = d
    return inputs


def test_table1_rows_columns_paper_values_and_ordering(folders, tmp_path):
    from splatrl.stages import table1

    good = {"coarse": 0.05, "coverage_31": 0.04, "random_31": 0.045, "splatrl_31": 0.03, "splatrl_62": 0.02,
            "splatrl_geo_31": 0.028, "splatrl_fisher_31": 0.029, "fisher_greedy_31": 0.025, "gt_floor": 0.002}  # fmt: skip
    (tmp_path / "in").mkdir()
    (tmp_path / "out").mkdir()
    table1.run({"coverage": RULE}, _table_inputs(folders, tmp_path / "in", good), tmp_path / "out")
    t = pd.read_csv(tmp_path / "out" / "table1.csv")
    assert list(t.columns) == COLUMNS
    assert list(t["row"]) == list(ROWS)
    rows = t.set_index("row")
    assert rows.loc["splatrl_62", "captures"] == 61 and rows.loc["splatrl_62", "delta_v_mps"] == pytest.approx(0.75)
    assert rows.loc["coverage_31", "captures"] == 31 and rows.loc["coarse", "captures"] == 0
    assert rows.loc["random_31", "delta_v_mps"] == 0.0
    assert rows.loc["splatrl_31", "hd95"] == pytest.approx(0.06)
    assert np.isnan(rows.loc["gt_floor", "psnr_in_cone"]) and rows.loc["coarse", "psnr_out_cone"] == 30.25
    for key, (_, c, h95, h) in PAPER_TABLE1.items():
        assert (rows.loc[key, "paper_chamfer"], rows.loc[key, "paper_hd95"], rows.loc[key, "paper_hd"]) == (c, h95, h)
    assert np.isnan(rows.loc["coarse", "paper_chamfer"])
    md = (tmp_path / "out" / "table1.md").read_text()
    assert sum(line.startswith("| ") for line in md.splitlines()) == len(ROWS) + 1  # header + one line per row
    assert "0.0704" in md and "Ground-truth depth floor" in md
    assert "ordering (Splat-RL 62 < Splat-RL 31 < heuristic coverage on Chamfer, HD95 and HD) holds" in md
    assert json.loads((tmp_path / "out" / "ordering.json").read_text())["paper_ordering_holds"] is True
    sets = pd.read_csv(tmp_path / "out" / "capture_sets.csv").set_index("set")
    assert list(sets.index) == ["coverage", "splatrl-1", "splatrl-2", "splatrl-geo", "splatrl-fisher",
                                "random (control)", "fisher-greedy (reference)"]
    assert rows.loc["splatrl_geo_31", "captures"] == 31 and rows.loc["splatrl_geo_31", "delta_v_mps"] == 0.75
    assert sets.loc["splatrl-1", "in_cone_fraction"] == 1.0 and sets.loc["coverage", "in_cone_fraction"] == 0.0
    assert sets.loc["splatrl-2", "n_captures"] == 30
    # waypoints under the config's rule, the same for every set: the coarse view (+z, lit) inspects
    # the pole's waypoints, the Splat-RL sets (about +z) a ring around them, coverage (about -z) the south's
    normals = fibonacci_waypoints(RULE["n_waypoints"])
    initial = normals[:, 2] >= np.cos(np.radians(RULE["view_angle_deg"]))
    north, south = _rule_hits(1.0, normals), _rule_hits(-1.0, normals)
    assert initial.any() and (north & ~initial).any() and (south & ~initial).any()
    assert sets.loc["splatrl-1", "waypoints_final"] == pytest.approx((initial | north).mean())
    assert sets.loc["coverage", "waypoints_final"] == pytest.approx((initial | south).mean())
    overlap = pd.read_csv(tmp_path / "out" / "capture_overlap.csv", index_col=0)
    assert overlap.loc["splatrl-1", "splatrl-2"] == 1.0 and overlap.loc["splatrl-1", "coverage"] == 0.0
    assert_figure(tmp_path / "out" / "fig8_depth.png", 500, 800, pdf=True)  # 5 rows x 3 views

    bad = {**good, "splatrl_62": 0.035}
    (tmp_path / "in2").mkdir()
    (tmp_path / "out2").mkdir()
    with no_figure_files():  # this run's table only
        table1.run({"coverage": RULE}, _table_inputs(folders, tmp_path / "in2", bad), tmp_path / "out2")
    md = (tmp_path / "out2" / "table1.md").read_text()
    assert "does not hold in this run on chamfer (0.0350 / 0.0300 / 0.0400)" in md


def test_table1_names_missing_inputs(folders, tmp_path):
    from splatrl.stages import table1

    with pytest.raises(KeyError, match="metrics_gt_floor"):
        table1.run({}, {"target": folders / "target"}, tmp_path)
