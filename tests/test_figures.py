"""Stage ``figures``: files written, and figures.json's numbers against values computed here from
the synthetic fixture (numpy on the raw tables, not the plotting module's functions)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from rollout_fixture import N_VIEWS, coarse_views, write_figure_inputs
from splatrl.config import default_config
from splatrl.env.coverage import fibonacci_waypoints
from splatrl.stages.figures import run
from conftest import assert_figure, no_figure_files

FIGURES = ("fig3_coverage", "fig4_splatrl_1", "fig4b_splatrl_geo", "fig4c_splatrl_fisher", "fig5_splatrl_2",
           "fig6_illumination", "fig7_psnr_change", "fig7_psnr_change_contexts")  # fmt: skip




def _run_figures(root):
    roles = write_figure_inputs(root / "in")
    out = root / "out"
    out.mkdir()
    cfg = default_config()  # the paper's inspection radius and coverage rule, which the checks below assume
    cov = cfg["coverage"]
    assert (cfg["env"]["r_inspect_m"], cov["view_angle_deg"], cov["sun_angle_deg"]) == (250.0, 30.0, 60.0)
    run({"env": cfg["env"], "coverage": cfg["coverage"]}, roles, out)
    return roles, out, json.loads((out / "figures.json").read_text())


@pytest.fixture(scope="module")
def figures_run(tmp_path_factory):
    """The stage on the synthetic folders, figures not written (the numbers tests read figures.json)."""
    with no_figure_files():
        return _run_figures(tmp_path_factory.mktemp("figures"))


def _psnr_matrix(folder):
    """Lit PSNR [n_lit_contexts, V] of a fixture grid, rows by context, columns by view."""
    t = pd.read_csv(folder / "psnr_grid.csv")
    t = t[~t["eclipse"].astype(bool)].sort_values(["context", "view"])
    return t["psnr"].to_numpy().reshape(-1, N_VIEWS), t[t["context"] == t["context"].iloc[0]]["view_z"].to_numpy()


@pytest.mark.slow
def test_every_figure_is_a_png_and_a_one_page_pdf(tmp_path):
    _, out, doc = _run_figures(tmp_path)
    for stem in FIGURES:
        assert_figure(out / f"{stem}.png", pdf=True)
    assert sorted(doc["files"]) == sorted(f"{stem}.{ext}" for stem in FIGURES for ext in ("png", "pdf"))


def test_psnr_change_numbers(figures_run):
    roles, _, doc = figures_run
    coarse, view_z = _psnr_matrix(roles["psnr_grid_coarse"])
    meta = json.loads((roles["dataset"] / "meta.json").read_text())
    assert meta["cone_axis"] == [0.0, 0.0, 1.0]
    cone = view_z >= np.cos(np.radians(meta["cone_half_angle_deg"])) - 1e-12
    assert doc["n_views"] == N_VIEWS and doc["n_views_in_cone"] == int(cone.sum())
    assert doc["psnr"]["coarse"]["mean_psnr_db"] == pytest.approx(coarse.mean())
    assert doc["psnr"]["coarse"]["mean_psnr_db_in_cone"] == pytest.approx(coarse[:, cone].mean())
    for name in ("coverage_31", "random_31", "splatrl_31", "splatrl_62"):
        model, _ = _psnr_matrix(roles[f"psnr_grid_{name}"])
        d = (model - coarse).mean(axis=0)  # per view: mean over lit contexts
        got = doc["psnr"][name]
        assert got["mean_psnr_db"] == pytest.approx(model.mean())
        assert got["mean_delta_psnr_db"] == pytest.approx(d.mean())
        assert got["mean_delta_psnr_db_in_cone"] == pytest.approx(d[cone].mean())
        assert got["mean_delta_psnr_db_outside_cone"] == pytest.approx(d[~cone].mean())
        assert got["fraction_of_views_improved"] == pytest.approx((d > 0).mean())
    assert len(doc["fig7_contexts"]) == 4 and set(doc["fig7_contexts"]) <= set(doc["lit_contexts"])


def test_policy_numbers(figures_run):
    roles, _, doc = figures_run
    cos_view, cos_sun = np.cos(np.radians(30.0)), np.cos(np.radians(60.0))  # the default rule (_run_figures)
    n = fibonacci_waypoints(100)  # its 100 waypoints

    def rule(views, suns):
        return (views @ n.T >= cos_view) & (suns @ n.T >= cos_sun)

    views, suns, eclipse = coarse_views()
    initial = rule(views[~eclipse], suns[~eclipse]).any(axis=0)
    assert 0 < initial.sum() < len(n)
    for key, role in (("coverage", "rollout_coverage"), ("splatrl_1", "rollout_splatrl_1"),
                      ("splatrl_2", "rollout_splatrl_2"), ("random", "control_random")):  # fmt: skip
        caps = pd.read_csv(roles[role] / "captures.csv")
        got = doc["policies"][key]
        assert got["n_captures"] == len(caps)
        assert got["mean_lit_fraction"] == pytest.approx(caps["lit_fraction"].mean())
        assert got["mean_brightness"] == pytest.approx(caps["mean_brightness"].mean())
        assert got["best_capture_index"] == int(caps["index"][caps["lit_fraction"].idxmax()])
        assert got["waypoints_initial"] == int(initial.sum())  # the same coarse views for every set
        seen = rule(caps[["view_x", "view_y", "view_z"]].to_numpy(), caps[["sun_x", "sun_y", "sun_z"]].to_numpy())
        assert got["waypoints_final"] == int((seen.any(axis=0) | initial).sum())
    assert "range_min_m" not in doc["policies"]["random"]  # the control has no trajectory


def test_missing_column_and_role_are_named(tmp_path):
    roles = write_figure_inputs(tmp_path / "in")
    cfg = {k: default_config()[k] for k in ("env", "coverage")}
    caps = pd.read_csv(roles["rollout_splatrl_1"] / "captures.csv").drop(columns="lit_fraction")
    caps.to_csv(roles["rollout_splatrl_1"] / "captures.csv", index=False)
    with pytest.raises(ValueError, match=r"captures.csv: missing column\(s\) \['lit_fraction'\]"):
        run(cfg, roles, tmp_path)
    del roles["rollout_coverage"]
    with pytest.raises(ValueError, match="rollout_coverage"):
        run(cfg, roles, tmp_path)
