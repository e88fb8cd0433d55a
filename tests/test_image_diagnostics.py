"""The sweep summary's image diagnostics (splatrl.stats.captures): the capture sets' image
quantities over seeds and how their paired differences track the metrics', on synthetic table1
folders with capture-set tables whose numbers are chosen here."""

import numpy as np
import pandas as pd
import pytest

from splatrl.stages import sweep_summary
from splatrl.stats import captures
from test_stats import SWEEP, base_values, write_table

SETS = ("coverage", "splatrl-1", "splatrl-2", "splatrl-geo", "random (control)")


def write_sets(folder, seed: int, wing_gap: float):
    """capture_sets.csv of every set at plausible values; splatrl-1's withheld-wing fraction is
    coverage's plus ``wing_gap``."""
    rows = []
    for i, name in enumerate(SETS):
        rows.append({"set": name, "mean_psnr_pre": 21.0 + i + 0.1 * seed, "mean_lit_fraction": 0.8 - 0.01 * i,
                     "mean_brightness": 0.25, "mean_wing_fraction": 0.12 + (wing_gap if name == "splatrl-1" else 0.0),
                     "mean_wing_lit_fraction": 0.7 + 0.01 * seed * i, "n_captures": 31, "n_forced": 0,
                     "waypoints_initial": 0.28, "waypoints_final": 0.6, "in_cone_fraction": 1.0})  # fmt: skip
    pd.DataFrame(rows).to_csv(folder / "capture_sets.csv", index=False)


def sweep_with_sets(tmp_path, gaps):
    """Seeds whose splatrl-1 set has ``gaps[s]`` more withheld wing in frame than coverage's, and
    whose Splat-RL-31 wing completeness is coverage's plus 2 × that gap (so r = +1)."""
    inputs = {}
    for s, gap in enumerate(gaps):
        base = base_values(s)
        folder = write_table(tmp_path / f"t{s}", s, {"wing_completeness": base["wing_completeness"] + 2 * gap})
        write_sets(folder, s, gap)
        inputs[f"table1_seed{s}"] = folder
    out = tmp_path / "out"
    out.mkdir()
    sweep_summary.run({"sweep": {**SWEEP, "seeds": list(range(len(gaps)))}}, inputs, out)
    return out


def test_the_tracking_finds_a_difference_that_follows_the_images(tmp_path):
    gaps = [-0.03, 0.01, 0.02, -0.01, 0.04, 0.0]
    out = sweep_with_sets(tmp_path, gaps)
    track = pd.read_csv(out / "image_tracking.csv")
    row = track.query("comparison == 'splatrl_31 - coverage_31' and quantity == 'mean_wing_fraction'").iloc[0]
    assert row["n_seeds"] == 6 and row["mean_diff"] == pytest.approx(np.mean(gaps))
    assert row["sd_diff"] == pytest.approx(np.std(gaps, ddof=1))
    assert row["r_wing_completeness"] == pytest.approx(1.0)
    # the Chamfer difference is 0 at every seed: no correlation is defined
    assert np.isnan(row["r_chamfer"])
    # a model refined from two sets (Splat-RL-62) has no single set and is in no comparison here
    assert not track["comparison"].str.contains("splatrl_62").any()
    sets = pd.read_csv(out / "image_sets.csv").set_index(["set", "quantity"])
    assert sets.loc[("coverage", "mean_psnr_pre"), "mean"] == pytest.approx(np.mean([21.0 + 0.1 * s for s in range(6)]))
    md = (out / "summary.md").read_text()
    assert "## What the images explain" in md and "With 6 seeds, |r| ≥ 0.81" in md


def test_a_seed_without_a_capture_set_table_is_named(tmp_path):
    inputs = {}
    for s in range(3):
        folder = write_table(tmp_path / f"t{s}", s)
        if s != 1:
            write_sets(folder, s, 0.0)
        inputs[f"table1_seed{s}"] = folder
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(FileNotFoundError, match=r"t1/capture_sets.csv not found \(seeds \[1\]"):
        sweep_summary.run({"sweep": {**SWEEP, "seeds": [0, 1, 2]}}, inputs, out)


def test_tables_without_capture_sets_give_no_section(tmp_path):
    inputs = {f"table1_seed{s}": write_table(tmp_path / f"t{s}", s) for s in range(3)}
    out = tmp_path / "out"
    out.mkdir()
    sweep_summary.run({"sweep": {**SWEEP, "seeds": [0, 1, 2]}}, inputs, out)
    assert not (out / "image_tracking.csv").exists() and "What the images explain" not in (out / "summary.md").read_text()


def test_critical_r_and_the_file_name():
    from scipy import stats

    # |r| at which the t-test of r = 0 gives p = 0.05 exactly
    for n in (5, 10):
        r = captures.critical_r(n, 0.05)
        t = r * np.sqrt((n - 2) / (1 - r * r))
        assert 2 * stats.t.sf(t, n - 2) == pytest.approx(0.05)
    from splatrl.stages.table1 import CAPTURE_SETS_FILE

    assert captures.CAPTURE_SETS_FILE == CAPTURE_SETS_FILE


def test_a_seed_short_of_its_budget_leaves_the_tracking(tmp_path):
    """Seed 2's Splat-RL-31 had 25 of 31 images: the tracking of its comparisons uses the other
    seeds only (as the paired statistics do)."""
    gaps = [-0.03, 0.01, 0.02, -0.01, 0.04]
    inputs = {}
    for s, gap in enumerate(gaps):
        folder = write_table(tmp_path / f"t{s}", s)
        t = pd.read_csv(folder / "table1.csv")
        t["budget"] = t["captures"]
        if s == 2:
            t.loc[t["row"] == "splatrl_31", "captures"] = 25
        t.to_csv(folder / "table1.csv", index=False)
        write_sets(folder, s, gap)
        inputs[f"table1_seed{s}"] = folder
    out = tmp_path / "out"
    out.mkdir()
    sweep_summary.run({"sweep": {**SWEEP, "seeds": list(range(5))}}, inputs, out)
    track = pd.read_csv(out / "image_tracking.csv")
    row = track.query("comparison == 'splatrl_31 - coverage_31' and quantity == 'mean_wing_fraction'").iloc[0]
    assert row["n_seeds"] == 4 and row["mean_diff"] == pytest.approx(np.mean([g for s, g in enumerate(gaps) if s != 2]))
    other = track.query("comparison == 'coverage_31 - random_31'")
    assert (other["n_seeds"] == 5).all()
