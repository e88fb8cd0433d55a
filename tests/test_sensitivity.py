"""Sensitivity study: the mechanism number (geometry only), the self-shadowing target variant, the
target-pixel error measure, the plan's per-setting jobs (shared keys) and the summary stage."""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from splatrl.config import ConfigError, default_config
from splatrl.env.config import CoverageConfig
from splatrl.orbit.config import OrbitConfig
from splatrl.pipeline import all_jobs, load_config, plan
from splatrl.render import GroundTruthRenderer
from splatrl.render.camera import look_at
from splatrl.reward.psnr import compute_psnr_grid
from splatrl.stages import sensitivity_summary
from splatrl.stats.mechanism import mechanism_numbers, pair_table
from splatrl.target.spacecraft import TargetConfig, build_target
from conftest import assert_figure
from test_stats import SWEEP, base_values, write_table

SMALL = dict(n_contexts=12, n_views=40, image_size=32, camera_distance=20.0, cone_half_angle_deg=150.0, threads=1,
             withheld_part="wing_pos", wing_lit_min=0.05, render_cfg=default_config()["render"])  # fmt: skip
ORBIT, COVERAGE = OrbitConfig.default(), CoverageConfig.default()


def _wing_lit_px(target, sun, view=(1.0, 0.3, 0.5), size=64):
    g = GroundTruthRenderer(target, threads=1, **default_config()["render"])
    v = np.asarray(view) / np.linalg.norm(view)
    vm, K = look_at(v, 20.0, target.radius, size, size)
    o = g.render(vm, K, size, size, np.asarray(sun, float))
    wing = np.flatnonzero(target.face_labels == target.label_names.index("wing_pos"))
    return int((np.isin(o["face"], wing) & o["lit"]).sum()), int(np.isin(o["face"], wing).sum())


def test_shade_dish_shadows_the_withheld_wing_near_zenith_sun_only():
    plain, shaded = build_target(TargetConfig.default()), build_target(TargetConfig.default(shade_dish_radius_m=0.22))
    lit0, seen0 = _wing_lit_px(plain, [1.0, 0.0, 0.0])
    lit1, seen1 = _wing_lit_px(shaded, [1.0, 0.0, 0.0])
    assert lit0 > 0.9 * seen0  # the default wing is fully lit by a zenith Sun
    assert lit1 < 0.5 * seen1  # the dish shades most of it
    far = [math.cos(math.radians(75)), math.sin(math.radians(75)), 0.0]
    lit2, seen2 = _wing_lit_px(shaded, far)
    assert lit2 > 0.85 * seen2  # a low Sun passes beside the dish
    assert len(shaded.mesh.faces) > len(plain.mesh.faces)
    assert abs(shaded.span - plain.span) < 0.01 * plain.span  # D stays the wing span
    with pytest.raises(ConfigError, match="shade_dish_radius_m"):
        TargetConfig.default(shade_dish_radius_m=-0.1)


def test_mechanism_number_follows_the_coverage_rule():
    t = build_target(TargetConfig.default())
    strict = pair_table(t, ORBIT, CoverageConfig.default(view_angle_deg=30.0, sun_angle_deg=60.0), **SMALL)
    loose = pair_table(t, ORBIT, CoverageConfig.default(view_angle_deg=30.0, sun_angle_deg=90.0), **SMALL)
    everything = pair_table(t, ORBIT, CoverageConfig.default(view_angle_deg=180.0, sun_angle_deg=180.0), **SMALL)
    ms, ml, me = (mechanism_numbers(p) for p in (strict, loose, everything))
    # The same geometry: the same pairs see the wing lit whatever the rule.
    assert (strict["wing_lit"] == loose["wing_lit"]).all() and ms["n_wing_lit"] > 10
    assert me["mechanism"] == 1.0 and me["admitted_share"] == 1.0
    assert 0.0 < ms["mechanism"] < ml["mechanism"] <= 1.0  # a looser Sun angle admits more lit-wing pairs
    # By hand from the table: P(admitted | wing lit).
    lit = strict[strict["wing_lit"]]
    assert ms["mechanism"] == pytest.approx(lit["admitted"].mean())
    assert ms["n_contexts_lit"] < 12  # eclipse contexts are left out
    assert set(strict.columns) >= {"wing_lit_share", "admitted", "in_cone"}


def test_mechanism_sees_the_self_shadow():
    plain = mechanism_numbers(pair_table(build_target(TargetConfig.default()), ORBIT, COVERAGE, **SMALL))
    shaded = mechanism_numbers(pair_table(build_target(TargetConfig.default(shade_dish_radius_m=0.22)), ORBIT,
                                          COVERAGE, **SMALL))  # fmt: skip
    assert shaded["n_wing_lit"] < plain["n_wing_lit"]
    assert shaded["precision"] < plain["precision"]  # more admitted pairs show a shadowed wing


def test_mechanism_rejects_bad_input():
    t = build_target(TargetConfig.default())
    with pytest.raises(ValueError, match="withheld_part 'wing_x'"):
        pair_table(t, ORBIT, COVERAGE, **{**SMALL, "withheld_part": "wing_x"})
    with pytest.raises(ValueError, match="wing_lit_min"):
        pair_table(t, ORBIT, COVERAGE, **{**SMALL, "wing_lit_min": 1.5})


def _square_renderers(offset=0.1):
    h = w = 20
    mask = np.zeros((h, w), bool)
    mask[5:10, 5:10] = True  # 25 of 400 pixels show the target
    gt = np.zeros((h, w, 3))
    gt[mask] = 0.5
    pred = gt.copy()
    pred[mask] += offset
    return (lambda *a: pred), (lambda *a: {"rgb": gt, "mask": mask}), (lambda *a: gt), w, h


def test_target_measure_scores_target_pixels_only():
    rp, rg, rg_plain, w, h = _square_renderers(0.1)
    ctx = [{"index": 0, "true_anomaly": 0.0, "sun_dir": [1.0, 0.0, 0.0], "eclipse": False}]
    views = np.array([[1.0, 0.0, 0.0]])
    cam = lambda v: (np.eye(4), np.eye(3))  # noqa: E731
    img, _ = compute_psnr_grid(rp, rg, cam, ctx, views, w, h, 20.0, 35.0, measure="image")
    tgt, _ = compute_psnr_grid(rp, rg, cam, ctx, views, w, h, 20.0, 35.0, measure="target")
    assert tgt["psnr"].iloc[0] == pytest.approx(20.0)  # MSE 0.01 on the target's pixels
    assert img["psnr"].iloc[0] == pytest.approx(20.0 + 10 * math.log10(400 / 25))  # diluted by the background
    plain, _ = compute_psnr_grid(rp, rg_plain, cam, ctx, views, w, h, 20.0, 35.0, measure="image")  # an array GT works
    assert plain["psnr"].iloc[0] == pytest.approx(img["psnr"].iloc[0])
    with pytest.raises(ValueError, match="needs render_gt to return a dict"):
        compute_psnr_grid(rp, rg_plain, cam, ctx, views, w, h, 20.0, 35.0, measure="target")
    with pytest.raises(ValueError, match="measure must be one of"):
        compute_psnr_grid(rp, rg, cam, ctx, views, w, h, 20.0, 35.0, measure="ssim")


def _cfg(repo_root, overlay=None):
    paths = [repo_root / "config" / "config.yaml", repo_root / "config" / "quick.yaml",
             repo_root / "config" / "sensitivity.yaml"]  # fmt: skip
    return load_config(paths, overlay)


def test_plan_shares_what_a_setting_does_not_change(repo_root):
    cfg = _cfg(repo_root)
    jobs = plan(cfg)
    settings = cfg["sensitivity"]["settings"]
    assert {f"mechanism_{n}" for n in settings} <= set(jobs)
    assert "table1_self_shadow_seed2" in jobs and "sensitivity_summary" in jobs
    # The base setting is the sweep's experiment: same keys.
    for s in (0, 1, 2):
        assert jobs[f"table1_default_seed{s}"].key == jobs[f"table1_seed{s}"].key
    aj = {n: all_jobs({n: jobs[n]}) for n in ("table1_default_seed0", "table1_coverage_sun_90_seed0",
                                             "table1_refine_3x_seed0", "table1_self_shadow_seed0")}  # fmt: skip

    def keys(name, stage):
        return {k for (st, k) in aj[name] if st == stage}

    base, cov, ref, shade = (f"table1_{n}_seed0" for n in ("default", "coverage_sun_90", "refine_3x", "self_shadow"))
    # Coverage's Sun angle: dataset, coarse GS and the reward model are shared.
    for stage in ("dataset", "coarse_gs", "reward_model"):
        assert keys(base, stage) & keys(cov, stage), stage
    # ... and everything of the Splat-RL policies and the controls: their policies (both
    # iterations), rollouts, captures and refined models never read the coverage rule, which only
    # the coverage policy's jobs and table1/figures (the waypoint diagnostic) read.
    def kind_keys(name, stage, kind):
        return {j.key for (st, _), j in aj[name].items() if st == stage and (j.cfg.get("variant") or {}).get("kind") == kind}

    for stage in ("train_policy", "rollout"):
        splat = kind_keys(base, stage, "splatrl")
        assert len(splat) >= 3 and splat == kind_keys(cov, stage, "splatrl"), stage  # iteration 1, geometry, iteration 2
        assert not (kind_keys(base, stage, "coverage") & kind_keys(cov, stage, "coverage")), stage
    assert keys(base, "control") and keys(base, "control") == keys(cov, "control")  # the random control
    assert len(keys(base, "refine") - keys(cov, "refine")) == 1  # only coverage-31 is refined again
    assert all("coverage" not in j.cfg for (st, _), j in aj[cov].items()
               if st in ("train_policy", "rollout") and j.cfg["variant"]["kind"] == "splatrl")  # fmt: skip
    # Refinement iterations: the policies and rollouts are shared, the refinements are not.
    assert keys(base, "train_policy") & keys(ref, "train_policy")
    assert not (keys(base, "refine") & keys(ref, "refine"))
    # A different target shares nothing downstream of it.
    assert not (keys(base, "dataset") & keys(shade, "dataset"))
    # The mechanism number depends on geometry only: the dB-bounds setting has the default's.
    assert jobs["mechanism_bounds_15_30"].key == jobs["mechanism_default"].key
    assert jobs["mechanism_coverage_sun_90"].key != jobs["mechanism_default"].key


@pytest.mark.slow
def test_plan_runs_a_subset_and_names_bad_settings(repo_root):
    cfg = _cfg(repo_root, {"sensitivity": {"run": ["default"]}})
    jobs = plan(cfg)
    assert "table1_default_seed0" in jobs and "table1_beta_30_seed0" not in jobs
    assert "mechanism_beta_30" in jobs  # every setting's mechanism number
    with pytest.raises(ConfigError, match="'sensitivity.run': 'nope'"):
        plan(_cfg(repo_root, {"sensitivity": {"run": ["nope"]}}))
    with pytest.raises(ConfigError, match="sensitivity setting 'bad'.*coverage.sun_angle_deg"):
        plan(_cfg(repo_root, {"sensitivity": {"settings": {"bad": {"coverage": {"sun_angle_deg": "wide"}}}}}))
    with pytest.raises(ConfigError, match="sensitivity.settings.loop.sweep"):
        plan(_cfg(repo_root, {"sensitivity": {"settings": {"loop": {"sweep": {"seeds": [0, 1]}}}}}))


def _mechanism_folder(path, mechanism):
    path.mkdir(parents=True)
    (path / "mechanism.json").write_text(json.dumps({
        "mechanism": mechanism, "mechanism_in_cone": mechanism - 0.01, "precision": 0.5,
        "wing_lit_share_of_pairs": 0.3, "admitted_share": 0.4}))  # fmt: skip
    return path


SEEDS = [0, 1, 2]
GAINS = {"low": 0.6, "high": 0.95}  # Splat-RL's wing Chamfer as a share of coverage's


def _two_settings_summary(tmp_path) -> Path:
    """The summary stage on settings "low" and "high" (3 seeds each) and "idle" (not run)."""
    inputs = {}
    for name, share in GAINS.items():
        for s in SEEDS:
            wing = base_values(s)["wing_chamfer"] * share
            inputs[f"table1_{name}_seed{s}"] = write_table(tmp_path / f"{name}{s}", s, {"wing_chamfer": wing})
    mech = {"low": 0.4, "high": 0.9, "idle": 0.7}
    for name, m in mech.items():
        inputs[f"mechanism_{name}"] = _mechanism_folder(tmp_path / f"m_{name}", m)
    out = tmp_path / "out"
    out.mkdir()
    variant = {"settings": {"low": {"a": 1}, "high": {"b": 2}, "idle": {"c": 3}}, "run": ["low", "high"], "seeds": SEEDS}
    sensitivity_summary.run({"sweep": SWEEP, "variant": variant}, inputs, out)
    return out


def test_summary_signs_the_advantage_and_lists_every_setting(tmp_path, without_figure_files):
    seeds, gains = SEEDS, GAINS
    out = _two_settings_summary(tmp_path)
    comps = pd.read_csv(out / "comparisons.csv")
    prim = comps[(comps["comparison"] == "splatrl_31 - coverage_31") & (comps["metric"] == "wing_chamfer")]
    adv = dict(zip(prim["setting"], prim["advantage"]))
    for name, share in gains.items():
        expect = np.mean([base_values(s)["wing_chamfer"] * (1 - share) for s in seeds])
        assert adv[name] == pytest.approx(expect)  # positive: lower wing Chamfer favours Splat-RL
    assert (prim["wins"] == 3).all()
    tie = comps[(comps["comparison"] == "splatrl_31 - coverage_31") & (comps["metric"] == "chamfer")]
    assert (tie["advantage"] == 0).all()
    settings = pd.read_csv(out / "settings.csv")
    assert list(settings["setting"]) == ["high", "idle", "low"] and list(settings["ran"]) == [True, False, True]
    md = (out / "sensitivity.md").read_text()
    assert "| idle |" in md and "no (0)" in md and "a rank correlation needs at least 3" in md
    corr = pd.read_csv(out / "correlations.csv")
    assert corr["spearman_rho"].isna().all()  # 2 settings ran


@pytest.mark.slow
def test_summary_figure(tmp_path):
    assert_figure(_two_settings_summary(tmp_path) / "sensitivity.png", pdf=True)


def test_summary_correlation_with_three_settings(tmp_path, without_figure_files):
    seeds = [0, 1, 2]
    inputs = {}
    for name, share, m in (("a", 0.5, 0.3), ("b", 0.7, 0.5), ("c", 0.9, 0.8)):
        for s in seeds:
            inputs[f"table1_{name}_seed{s}"] = write_table(
                tmp_path / f"{name}{s}", s, {"wing_chamfer": base_values(s)["wing_chamfer"] * share})
        inputs[f"mechanism_{name}"] = _mechanism_folder(tmp_path / f"m{name}", m)
    out = tmp_path / "out"
    out.mkdir()
    variant = {"settings": {"a": {}, "b": {}, "c": {}}, "run": ["a", "b", "c"], "seeds": seeds}
    sensitivity_summary.run({"sweep": SWEEP, "variant": variant}, inputs, out)
    corr = pd.read_csv(out / "correlations.csv").set_index("metric")
    assert corr.loc["wing_chamfer", "spearman_rho"] == pytest.approx(-1.0)  # advantage falls as mechanism rises
    assert "Spearman rho = -1.00" in (out / "sensitivity.md").read_text()


def test_summary_names_a_missing_mechanism(tmp_path):
    inputs = {f"table1_x_seed{s}": write_table(tmp_path / f"x{s}", s) for s in (0, 1)}
    with pytest.raises(KeyError, match=r"\['x'\] have tables but no mechanism"):
        sensitivity_summary.run({"sweep": SWEEP, "variant": {"settings": {"x": {}}, "run": ["x"], "seeds": [0, 1]}},
                                inputs, tmp_path)


def test_the_factors_pair_with_the_sweep_and_rerun_only_what_they_change(repo_root):
    """config/factors.yaml on top of config/sweep.yaml: every factor runs on five of the sweep's
    seeds, its base setting is the sweep's experiment (same keys), and factor (d) — refined models
    initialised from the coarse set's depth only — shares everything up to the rollouts."""
    cfg = load_config([repo_root / "config" / f for f in ("config.yaml", "sweep.yaml", "factors.yaml")])
    jobs = plan(cfg)
    seeds = cfg["sensitivity"]["seeds"]
    assert len(seeds) >= 5 and set(seeds) <= set(cfg["sweep"]["seeds"])
    assert {"refine_3x", "coverage_sun_90", "self_shadow", "captures_no_depth"} <= set(cfg["sensitivity"]["settings"])
    for s in seeds:
        assert jobs[f"table1_default_seed{s}"].key == jobs[f"table1_seed{s}"].key
    base, d = (all_jobs({n: jobs[n]}) for n in (f"table1_default_seed{seeds[0]}", f"table1_captures_no_depth_seed{seeds[0]}"))

    def keys(aj, stage):
        return {k for (st, k) in aj if st == stage}

    for stage in ("dataset", "coarse_gs", "control"):
        assert keys(base, stage) == keys(d, stage), stage
    # iteration 1 is shared (the coarse reward maps, the four iteration-1 policies, their
    # rollouts); iteration 2 reads splatrl-31's error map, which the factor changes, so it reruns
    for stage, shared, total in (("reward_model", 3, 4), ("train_policy", 4, 5), ("rollout", 4, 5)):
        assert len(keys(base, stage) & keys(d, stage)) == shared and len(keys(d, stage)) == total, stage
    assert keys(base, "refine").isdisjoint(keys(d, "refine")) and len(keys(d, "refine")) == len(keys(base, "refine")) == 7
    assert cfg["sensitivity"]["settings"]["refine_3x"]["refine"]["iterations"] == 3 * cfg["gs"]["iterations"]


def test_factor_effects_pair_each_setting_with_the_base_by_seed():
    """The change of the advantage is the setting's minus the base's at each seed (a seed only one
    of them has is left out), with numpy/scipy's mean, t interval and p-values."""
    from scipy import stats

    from splatrl.stats.sensitivity import factor_effects

    base = {0: 0.002, 1: 0.001, 2: 0.003, 3: 0.0015}
    change = {0: -0.001, 1: -0.0005, 2: -0.002, 3: 0.0001}
    rows = [{"setting": "default", "metric": "chamfer", "seed": s, "advantage": a} for s, a in base.items()]
    rows += [{"setting": "x", "metric": "chamfer", "seed": s, "advantage": base[s] + c} for s, c in change.items()]
    rows += [{"setting": "x", "metric": "chamfer", "seed": 9, "advantage": 5.0}]  # no base at seed 9
    eff = factor_effects(pd.DataFrame(rows), 0.95)
    r = eff.iloc[0]
    d = np.array(list(change.values()))
    assert (r["setting"], r["metric"], r["n_seeds"], r["seeds"]) == ("x", "chamfer", 4, "0 1 2 3")
    assert r["change"] == pytest.approx(d.mean()) and r["seeds_increased"] == 1
    assert r["ttest_p"] == pytest.approx(stats.ttest_1samp(d, 0.0).pvalue)
    assert r["wilcoxon_p"] == pytest.approx(stats.wilcoxon(d).pvalue)
    half = stats.t.ppf(0.975, 3) * d.std(ddof=1) / 2
    assert (r["change_ci_low"], r["change_ci_high"]) == pytest.approx((d.mean() - half, d.mean() + half))
    assert r["advantage_default"] == pytest.approx(np.mean(list(base.values())))
    assert factor_effects(pd.DataFrame(rows[4:]), 0.95).empty  # without the base nothing is compared


@pytest.mark.parametrize("change", [
    [-1.0, -0.5, -2.0, 0.125, 0.375],  # an ordinary change (binary fractions: exact sums)
    [0.0, 0.0, 0.0, 0.0, 0.0],  # a factor that leaves the metric alone (ΔV under refine_3x): p 1
    [0.25, 0.25, 0.25, 0.25, 0.25],  # identical non-zero changes: no variance, certain sign
])  # fmt: skip
def test_factor_effects_test_a_change_as_every_paired_comparison_tests_a_difference(change):
    """The change from the base goes through the same tests as a paired comparison A − B
    (``stats.seeds.compare``), edge cases included: one set of semantics for every paired p."""
    from splatrl.stats.seeds import compare
    from splatrl.stats.sensitivity import factor_effects

    base = [2.0, 1.0, 3.0, 1.5, 2.5]
    rows = [{"setting": "default", "metric": "chamfer", "seed": s, "advantage": a} for s, a in enumerate(base)]
    rows += [{"setting": "x", "metric": "chamfer", "seed": s, "advantage": a + c}
             for s, (a, c) in enumerate(zip(base, change))]  # fmt: skip
    r = factor_effects(pd.DataFrame(rows), 0.95).iloc[0]
    d = np.array([rows[5 + s]["advantage"] for s in range(5)]) - np.array(base)
    c = compare(d, np.zeros(5), lower_is_better=False, reps=10, confidence=0.95, rng=np.random.default_rng(0))
    assert r["ttest_p"] == pytest.approx(c["ttest_p"]) and r["wilcoxon_p"] == pytest.approx(c["wilcoxon_p"])
    assert (r["change_ci_low"], r["change_ci_high"]) == pytest.approx((c["diff_ci_low"], c["diff_ci_high"]))
    assert np.isfinite(r["ttest_p"])  # never NaN with 5 seeds, whatever the changes
    if not any(change):
        assert r["ttest_p"] == 1.0 and r["wilcoxon_p"] == 1.0
    elif len(set(change)) == 1:
        assert r["ttest_p"] == 0.0
