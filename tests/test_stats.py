"""Seed-sweep statistics (splatrl.stats, stage sweep_summary) on synthetic table1 folders, and the
oracle-31 capture choice of the control stage. Expected numbers are computed here with numpy."""

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from splatrl.config import ConfigError
from splatrl.validation import load_config
from splatrl.recon.table import COLUMNS, METRIC_COLUMNS, ROWS
from splatrl.stages import sweep_summary
from splatrl.stats.seeds import LOWER_IS_BETTER, read_seed_tables
from conftest import assert_figure, no_figure_files

SWEEP = {"seeds": [0, 1, 2, 3, 4], "bootstrap_reps": 300, "confidence": 0.95, "bootstrap_seed": 0, "significance": 0.05,
         "primary_metric": "chamfer"}


def base_values(seed: int) -> dict:
    """Plausible values of every metric for one seed, slightly different per seed."""
    s = 0.001 * seed
    return {"chamfer": 0.05 + s, "hd95": 0.12 + s, "hd": 0.3 + s, "wing_chamfer": 0.09 + s,
            "wing_completeness": 0.4 + s, "fscore": 0.5 + s, "psnr_in_cone": 25.0 + 10 * s,
            "psnr_out_cone": 33.0 + 10 * s, "delta_v_mps": 0.5 + s}  # fmt: skip


def write_table(folder, seed: int, splatrl_31: dict | None = None):
    """table1.csv with every row of Table 1 at :func:`base_values`; ``splatrl_31`` replaces that
    row's values (coverage_31 and the others keep the base values)."""
    folder.mkdir(parents=True)
    records = []
    for i, (row, label) in enumerate(ROWS.items()):
        vals = base_values(seed)
        if row == "splatrl_31" and splatrl_31:
            vals.update(splatrl_31)
        if row == "gt_floor":
            vals.update(psnr_in_cone=None, psnr_out_cone=None, delta_v_mps=None)
        records.append({"row": row, "method": label, **vals, "captures": 31})
    pd.DataFrame.from_records(records).reindex(columns=COLUMNS).to_csv(folder / "table1.csv", index=False)
    return folder


def better_splatrl(seed: int) -> dict:
    """Splat-RL (31) better than coverage (31) on every metric in every seed, by a margin larger
    than the spread over seeds (so it is also better than coverage of every other seed)."""
    b = base_values(seed)
    return {k: (v * 0.6 if LOWER_IS_BETTER[k] else v * 1.3) for k, v in b.items()}


def run_stage(tmp_path, seeds, splatrl_of=lambda s: None, sweep=SWEEP):
    inputs = {f"table1_seed{s}": write_table(tmp_path / f"t{s}", s, splatrl_of(s)) for s in seeds}
    out = tmp_path / "out"
    out.mkdir()
    sweep_summary.run({"sweep": {**sweep, "seeds": list(seeds)}}, inputs, out)
    return out


def test_every_table1_metric_has_a_direction():
    assert set(LOWER_IS_BETTER) == set(METRIC_COLUMNS) | {"delta_v_mps"}
    assert not LOWER_IS_BETTER["fscore"] and not LOWER_IS_BETTER["psnr_in_cone"] and LOWER_IS_BETTER["hd95"]


@pytest.fixture(scope="module")
def better_run(tmp_path_factory):
    """The stage on 5 seeds where Splat-RL (31) is better everywhere (figures not written)."""
    with no_figure_files():
        return run_stage(tmp_path_factory.mktemp("better"), range(5), better_splatrl)


def test_better_in_every_seed_gives_win_rate_1_and_the_smallest_p(better_run):
    out = better_run
    comps = pd.read_csv(out / "comparisons.csv")
    main = comps[comps["comparison"] == "splatrl_31 - coverage_31"].set_index("metric")
    assert set(main.index) == set(LOWER_IS_BETTER)
    assert (main["win_rate"] == 1.0).all()
    assert np.allclose(main["wilcoxon_p"], 2 / 2**5)  # 0.0625: the exact two-sided p when all 5 agree
    assert np.allclose(main["poi"], 1.0)
    # the mean difference is the numpy mean of the per-seed differences
    diff = np.mean([better_splatrl(s)["chamfer"] - base_values(s)["chamfer"] for s in range(5)])
    assert main.loc["chamfer", "mean_diff"] == pytest.approx(diff, rel=1e-5)
    assert main.loc["chamfer", "diff_ci_high"] < 0  # the t interval of a consistent difference excludes 0
    # the paired t-test rejects where 5 seeds' Wilcoxon cannot (p >= 0.0625 whatever the data)
    d = np.array([better_splatrl(s)["chamfer"] - base_values(s)["chamfer"] for s in range(5)])
    assert main.loc["chamfer", "ttest_p"] == pytest.approx(stats.ttest_1samp(d, 0).pvalue, rel=1e-6)
    assert main.loc["chamfer", "ttest_p"] < 0.05 and main.loc["chamfer", "role"] == "primary"
    sec = main[main["role"] == "secondary"]
    assert len(sec) == len(LOWER_IS_BETTER) - 1 and (sec["ttest_p_holm"] >= sec["ttest_p"]).all()
    md = (out / "summary.md").read_text()
    assert "0.0625" in md and "significant at 0.05" in md and "Primary metric: Chamfer / D" in md
    # splatrl_62 equals coverage here (both at the base values): it is worse than splatrl_31 everywhere
    second = comps[comps["comparison"] == "splatrl_62 - splatrl_31"]
    assert (second["win_rate"] == 0.0).all() and np.allclose(second["poi"], 0.0)


def test_per_model_mean_and_iqm_match_numpy(better_run):
    out = better_run
    summary = pd.read_csv(out / "summary.csv").set_index(["metric", "row"])
    for metric in ("chamfer", "psnr_in_cone"):
        x = np.array([better_splatrl(s)[metric] for s in range(5)])
        r = summary.loc[(metric, "splatrl_31")]
        assert r["mean"] == pytest.approx(x.mean(), rel=1e-5)
        assert r["std"] == pytest.approx(x.std(ddof=1), rel=1e-4)
        assert r["iqm"] == pytest.approx(np.sort(x)[1:4].mean(), rel=1e-5)  # 5 seeds: mean of the middle 3
        assert x.min() - 1e-9 <= r["iqm_ci_low"] <= r["iqm"] <= r["iqm_ci_high"] <= x.max() + 1e-9
    assert ("psnr_in_cone", "gt_floor") not in summary.index  # the floor has no PSNR
    assert summary.loc[("chamfer", "gt_floor"), "n_seeds"] == 5
    paired = pd.read_csv(out / "paired_differences.csv")
    p = paired[(paired["comparison"] == "splatrl_31 - coverage_31") & (paired["metric"] == "fscore")].sort_values("seed")
    expect = [better_splatrl(s)["fscore"] - base_values(s)["fscore"] for s in range(5)]
    assert np.allclose(p["difference"], expect, rtol=1e-6) and (p["favours"] == "a").all()


def test_no_difference(tmp_path, without_figure_files):
    out = run_stage(tmp_path, range(5))  # every model at the same values in every seed
    comps = pd.read_csv(out / "comparisons.csv")
    assert (comps["win_rate"] == 0).all() and (comps["ties"] == 5).all()
    assert np.allclose(comps["wilcoxon_p"], 1.0) and np.allclose(comps["poi"], 0.5)
    assert comps["verdict"].str.contains("no difference in any of the 5 seeds").all()


def test_six_consistent_seeds_can_be_significant(tmp_path, without_figure_files):
    out = run_stage(tmp_path, range(6), better_splatrl)
    main = pd.read_csv(out / "comparisons.csv").query("comparison == 'splatrl_31 - coverage_31'")
    assert np.allclose(main["wilcoxon_p"], 2 / 2**6)
    assert main["verdict"].str.contains(r": significant at 0\.05\.").all()
    assert main["verdict"].str.contains("Wilcoxon p = 0.0312").all()  # 2 / 2**6, beside the t-test's p
    assert "smallest two-sided exact Wilcoxon signed-rank p" not in (out / "summary.md").read_text()


def test_mixed_signs_are_not_a_win(tmp_path, without_figure_files):
    """Splat-RL better in 3 of 5 seeds only: win rate 0.6, p from the exact test."""
    from scipy import stats

    def mixed(s):
        return {"chamfer": base_values(s)["chamfer"] + (-0.01 if s < 3 else 0.002 * (s - 1))}

    out = run_stage(tmp_path, range(5), mixed)
    r = pd.read_csv(out / "comparisons.csv").query("comparison == 'splatrl_31 - coverage_31' and metric == 'chamfer'")
    d = np.array([mixed(s)["chamfer"] - base_values(s)["chamfer"] for s in range(5)])
    assert r["win_rate"].item() == pytest.approx(np.mean(d < 0))
    assert r["wilcoxon_p"].item() == pytest.approx(stats.wilcoxon(d).pvalue)
    assert "not significant" in r["verdict"].item()


@pytest.mark.slow
def test_figure_and_outputs(tmp_path):
    out = run_stage(tmp_path, range(5), better_splatrl)
    assert_figure(out / "sweep_summary.png", 800, 400, pdf=True)
    assert_figure(out / "paired_differences.png", 800, 400, pdf=True)
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["seeds"] == [0, 1, 2, 3, 4] and doc["smallest_wilcoxon_p"] == pytest.approx(0.0625)


def test_errors_name_the_role_and_column(tmp_path):
    good = {f"table1_seed{s}": write_table(tmp_path / f"g{s}", s) for s in range(2)}
    bad = tmp_path / "bad"
    bad.mkdir()
    pd.read_csv(good["table1_seed0"] / "table1.csv").drop(columns=["hd95"]).to_csv(bad / "table1.csv", index=False)
    with pytest.raises(KeyError, match=r"table1_seed7.*hd95"):
        sweep_summary.run({"sweep": SWEEP}, {**good, "table1_seed7": bad}, tmp_path)
    with pytest.raises(FileNotFoundError, match="table1_seed9"):
        sweep_summary.run({"sweep": SWEEP}, {**good, "table1_seed9": tmp_path / "nowhere"}, tmp_path)
    with pytest.raises(ValueError, match="at least 2 seeds"):
        sweep_summary.run({"sweep": SWEEP}, {"table1_seed0": good["table1_seed0"]}, tmp_path)
    with pytest.raises(ValueError, match="table1_seedx"):
        sweep_summary.run({"sweep": SWEEP}, {**good, "table1_seedx": bad}, tmp_path)
    short = tmp_path / "short"
    short.mkdir()
    t = pd.read_csv(good["table1_seed1"] / "table1.csv")
    t[t["row"] != "random_31"].to_csv(short / "table1.csv", index=False)
    with pytest.raises(KeyError, match="same models"):
        read_seed_tables({0: good["table1_seed0"], 1: short})


def test_sweep_config_and_plan(repo_root):
    from splatrl.pipeline import plan

    default = load_config([repo_root / "config" / "config.yaml"])
    cfg = load_config([repo_root / "config" / "config.yaml", repo_root / "config" / "sweep.yaml"])
    # the sweep is Table 1's experiment: only the seeds differ from the default, and ten of them
    assert len(cfg["sweep"]["seeds"]) >= 10 and {k: v for k, v in cfg.items() if k != "sweep"} == \
        {k: v for k, v in default.items() if k != "sweep"}
    quick = load_config([repo_root / "config" / "config.yaml", repo_root / "config" / "quick.yaml"])
    assert len(quick["sweep"]["seeds"]) >= 5 and quick["dataset"]["width"] < default["dataset"]["width"]
    jobs = plan(cfg)
    roles = set(jobs["sweep_summary"].inputs)
    assert roles == {f"table1_seed{s}" for s in cfg["sweep"]["seeds"]}
    assert len({j.key for j in jobs["sweep_summary"].inputs.values()}) == len(roles)  # one experiment per seed
    assert default["sweep"]["seeds"] == [] and "sweep_summary" not in plan(default)
    with pytest.raises(ConfigError, match="sweep.seeds"):
        load_config([repo_root / "config" / "config.yaml"], {"sweep": {"seeds": [3]}})
    with pytest.raises(ConfigError, match="sweep.confidence"):
        load_config([repo_root / "config" / "config.yaml"], {"sweep": {"confidence": 1.5}})


# -- oracle-31 -------------------------------------------------------------------------------------


def synthetic_grid(n_views: int = 60, contexts=(0, 1, 2), eclipse=(2,), seed: int = 0) -> pd.DataFrame:
    """A PSNR grid: Fibonacci views × contexts with random rewards; eclipse contexts get reward 1
    (higher than any lit reward) to show they are never chosen."""
    from splatrl.render.camera import fibonacci_sphere

    rng = np.random.default_rng(seed)
    views = fibonacci_sphere(n_views)
    rows = []
    for c in contexts:
        ecl = c in eclipse
        for i, v in enumerate(views):
            rows.append({"context": c, "true_anomaly": 0.5 * c, "eclipse": ecl, "sun_x": np.cos(c), "sun_y": np.sin(c),
                         "sun_z": 0.0, "view": i, "view_x": v[0], "view_y": v[1], "view_z": v[2],
                         "mse": np.nan, "psnr": np.nan, "reward": 1.5 if ecl else rng.uniform(0, 1)})  # fmt: skip
    return pd.DataFrame(rows)


def test_oracle_is_greedy_by_reward_novel_and_lit():
    from splatrl.rl.controls import oracle_views

    grid = synthetic_grid()
    chosen = oracle_views(grid, 10, novelty_deg=25.0)
    assert len(chosen) == 10
    lit = grid[~grid["eclipse"]]
    assert chosen["reward_seen"].iloc[0] == pytest.approx(lit["reward"].max())  # the best pair comes first
    assert (np.diff(chosen["reward_seen"]) <= 0).all()  # taken in order of reward
    v = chosen[["view_x", "view_y", "view_z"]].to_numpy()
    cos = v @ v.T
    assert (cos[~np.eye(10, dtype=bool)] <= np.cos(np.radians(25.0)) + 1e-12).all()  # mutually novel
    # the Sun and true anomaly are those of the chosen pair's context
    ctx = {0: 0.0, 1: 0.5}
    for r in chosen.itertuples():
        assert r.true_anomaly in ctx.values()
        c = [k for k, t in ctx.items() if t == r.true_anomaly][0]
        assert (r.sun_x, r.sun_y) == pytest.approx((np.cos(c), np.sin(c)))
    # greedy check against a direct loop over the sorted lit rows (numpy only)
    order = lit.sort_values(["reward", "psnr", "context", "view"], ascending=[False, True, True, True])
    taken = []
    for _, row in order.iterrows():
        u = row[["view_x", "view_y", "view_z"]].to_numpy(float)
        if all(np.degrees(np.arccos(np.clip(u @ w, -1, 1))) >= 25.0 for w in taken):
            taken.append(u)
        if len(taken) == 10:
            break
    assert np.allclose(np.array(taken), v)


def test_oracle_breaks_saturated_ties_by_the_larger_error():
    """Rewards saturate at 1 below 20 dB: among equal rewards the lower PSNR goes first."""
    from splatrl.rl.controls import oracle_views

    grid = synthetic_grid(n_views=20, contexts=(0, 1), eclipse=())
    grid["reward"] = 1.0
    grid["psnr"] = np.linspace(19.0, 5.0, len(grid))  # the last rows have the largest error
    chosen = oracle_views(grid, 5, novelty_deg=1.0)
    worst = grid.sort_values("psnr").iloc[0]
    assert (chosen["view"].iloc[0], chosen["true_anomaly"].iloc[0]) == (worst["view"], worst["true_anomaly"])
    assert set(chosen["true_anomaly"]) == {0.5}  # context 1 holds the lower PSNRs here


def test_oracle_names_a_shortfall():
    from splatrl.rl.controls import oracle_views

    with pytest.raises(RuntimeError, match="only .* of 40 mutually novel lit views"):
        oracle_views(synthetic_grid(n_views=30), 40, novelty_deg=10.0)


def test_batch_statistics_equal_rliables():
    """The bootstrap's batched IQM and probability of improvement are rliable's statistics."""
    from rliable import metrics

    from splatrl.stats.seeds import iqm_along, poi_along

    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(7, 5)), rng.normal(size=(7, 5)).round(0)  # rounded: ties too
    for i in range(7):
        assert iqm_along(x)[i] == pytest.approx(metrics.aggregate_iqm(x[i][:, None]))
        assert poi_along(x, y)[i] == pytest.approx(metrics.probability_of_improvement(x[i][:, None], y[i][:, None]))
    assert poi_along(y, y)[0] == pytest.approx(0.5)


def test_summary_lists_captures_per_seed_and_names_shortfalls(tmp_path, without_figure_files):
    inputs = {f"table1_seed{s}": write_table(tmp_path / f"t{s}", s) for s in (0, 1, 2)}
    for s, n in ((0, 55), (1, 62), (2, 62)):
        t = pd.read_csv(inputs[f"table1_seed{s}"] / "table1.csv")
        t.loc[t["row"] == "splatrl_62", "captures"] = n
        t.to_csv(inputs[f"table1_seed{s}"] / "table1.csv", index=False)
    out = tmp_path / "out"
    out.mkdir()
    sweep_summary.run({"sweep": {**SWEEP, "seeds": [0, 1, 2]}}, inputs, out)
    md = (out / "summary.md").read_text()
    assert "## Captures per seed" in md and "splatrl_62 at seed 0 (55 of 62)" in md
    counts = pd.read_csv(out / "captures.csv", index_col=0)
    assert counts.loc["splatrl_62", "0"] == 55 and counts.loc["coverage_31", "1"] == 31


def test_a_model_short_of_its_budget_is_left_out_of_its_comparisons(tmp_path, without_figure_files):
    """Seed 0's splatrl-62 had 55 of 62 images: it leaves that model's statistics and every
    comparison it enters at seed 0 (never compared as if matched); the others keep all seeds."""
    seeds = (0, 1, 2, 3)
    inputs = {f"table1_seed{s}": write_table(tmp_path / f"t{s}", s) for s in seeds}
    for s in seeds:
        t = pd.read_csv(inputs[f"table1_seed{s}"] / "table1.csv")
        t["budget"] = t["captures"]
        t.loc[t["row"] == "splatrl_62", ["captures", "budget"]] = (55 if s == 0 else 62), 62
        if s == 0:
            t.loc[t["row"] == "splatrl_62", "chamfer"] = 9.0  # would dominate any mean it entered
        t.to_csv(inputs[f"table1_seed{s}"] / "table1.csv", index=False)
    out = tmp_path / "out"
    out.mkdir()
    sweep_summary.run({"sweep": {**SWEEP, "seeds": list(seeds)}}, inputs, out)
    comps = pd.read_csv(out / "comparisons.csv", keep_default_na=False)
    c = comps[(comps["comparison"] == "splatrl_62 - splatrl_31") & (comps["metric"] == "chamfer")].iloc[0]
    assert c["n_seeds"] == 3 and str(c["excluded_seeds"]) == "0" and float(c["mean_a"]) < 1.0
    m = comps[(comps["comparison"] == "splatrl_31 - coverage_31") & (comps["metric"] == "chamfer")].iloc[0]
    assert m["n_seeds"] == 4 and m["excluded_seeds"] == ""
    models = pd.read_csv(out / "summary.csv")
    r = models[(models["row"] == "splatrl_62") & (models["metric"] == "chamfer")].iloc[0]
    assert r["n_seeds"] == 3 and r["n_excluded"] == 1 and r["max"] < 1.0
    md = (out / "summary.md").read_text()
    assert "Unmatched budgets, left out:** splatrl_62 at seed 0" in md
    # the primary comparisons both ways: with seed 0 left out, and with every seed (its 55 images)
    both = pd.read_csv(out / "primary_both_ways.csv", keep_default_na=False)
    two = both[both["comparison"] == "splatrl_62 - splatrl_31"].set_index("rule")
    assert list(two.index) == ["matched", "all seeds"] and set(both["metric"]) == {"chamfer"}
    assert two.loc["matched", "n_seeds"] == 3 and two.loc["all seeds", "n_seeds"] == 4
    assert float(two.loc["matched", "mean_diff"]) == pytest.approx(float(c["mean_diff"]))
    assert float(two.loc["all seeds", "mean_a"]) > 2.0  # seed 0's 9.0 enters
    assert (both[both["comparison"] == "splatrl_31 - coverage_31"]["n_seeds"] == 4).all()
    assert "## The primary comparisons two ways (Chamfer / D)" in md


def test_table1_marks_a_row_short_of_its_budget():
    from splatrl.recon.table import SHORT_MARK, build_table1, ordering_check, table1_markdown

    metrics = {k: {"chamfer": 0.05, "hd95": 0.1, "hd": 0.2} for k in ROWS}
    caps = {"coarse": (0, 0.0, 0), "coverage_31": (31, 1.0, 31), "random_31": (31, 0.0, 31),
            "splatrl_31": (31, 1.2, 31), "splatrl_62": (55, 2.0, 62)}  # fmt: skip
    table = build_table1(metrics, caps)
    assert table.set_index("row").loc["splatrl_62", ["captures", "budget"]].tolist() == [55, 62]
    holds, note = ordering_check(table)
    assert "Unmatched: splatrl_62" in note
    md = table1_markdown(table, note)
    assert f"55 of 62 {SHORT_MARK}" in md and "has 55 of its 62 images" in md
    full = build_table1(metrics, {**caps, "splatrl_62": (62, 2.0, 62)})
    assert SHORT_MARK not in table1_markdown(full, ordering_check(full)[1])



def test_paired_intervals_cover_at_small_n():
    """Coverage of the paired-difference interval (Student t, :func:`t_interval`) by simulation,
    vectorised: 40,000 samples of n differences, nominal 95 %. Normal data and a skewed one
    (gamma(4), skewness 1). Measured: 95.0 / 95.0 % normal, 93.2 / 93.7 % gamma at n = 5 / 10; the
    percentile bootstrap it replaces covered 84 / 90 % on normal data."""
    from splatrl.stats.seeds import t_interval

    rng = np.random.default_rng(12345)
    for n in (5, 10):
        for draw, mean in ((lambda shape: rng.normal(0.3, 2.0, size=shape), 0.3),
                           (lambda shape: rng.gamma(4.0, 0.5, size=shape), 2.0)):  # fmt: skip
            lo, hi = t_interval(draw((40000, n)), 0.95)
            coverage = float(np.mean((lo <= mean) & (mean <= hi)))
            assert coverage >= 0.93, (n, mean, coverage)


def test_holm_and_the_detectable_difference():
    from splatrl.stats.seeds import detectable_difference, holm

    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.5]), [0.04, 0.09, 0.09, 0.5])
    # paired t, alpha 0.05 two-sided, power 0.8: standardised effect 1.68 at n = 5, 1.00 at n = 10
    assert detectable_difference(1.0, 5) == pytest.approx(1.682, abs=2e-3)
    assert detectable_difference(2.0, 10) == pytest.approx(2 * 0.996, abs=4e-3)
    from scipy import stats as st  # the power at that effect is 0.8

    n, eff = 7, detectable_difference(1.0, 7)
    crit = st.t.ppf(0.975, n - 1)
    power = st.nct.sf(crit, n - 1, eff * np.sqrt(n)) + st.nct.cdf(-crit, n - 1, eff * np.sqrt(n))
    assert power == pytest.approx(0.8, abs=1e-6)
