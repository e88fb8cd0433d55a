"""The capture-opportunity diagnostic of a rollout: the env's own validity tests, vectorised, and
why states after the last capture could not give one."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from splatrl.env.inspection import make_inspection_env
from splatrl.pipeline import load_config
from splatrl.rl.opportunities import capture_opportunities

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def env():
    return make_inspection_env(load_config([ROOT / "config" / "config.yaml"]), "splatrl")


def test_capture_conditions_match_the_env_validity_flag(env):
    rng = np.random.default_rng(3)
    pos = rng.normal(size=(200, 3)) * rng.uniform(0.5, 400, size=(200, 1))
    nu = rng.uniform(0, 2 * math.pi, size=200)
    cond = env.capture_conditions(pos, nu)
    assert 0 < cond["eclipse"].sum() < 200 and 0 < cond["in_range"].sum() < 200
    for p, a, inr, ecl in zip(pos, nu, cond["in_range"], cond["eclipse"]):
        obs, _ = env.reset(seed=0, options={"state": [*p, 0.0, 0.0, 0.0], "true_anomaly": float(a)})
        assert bool(obs[12]) == (bool(inr) and not bool(ecl))  # obs[12]: I_valid at the state
    with pytest.raises(ValueError, match="3 positions but 2"):
        env.capture_conditions(pos[:3], nu[:2])


def test_states_after_the_last_capture_are_classified(env):
    period = 2 * math.pi / env.n
    grid = np.linspace(0, 2 * math.pi, 721)
    dark = env.capture_conditions(np.tile([0.0, 0.0, 100.0], (len(grid), 1)), grid)["eclipse"]
    assert 0 < dark.sum() < len(grid)
    lit_nu, dark_nu = float(grid[~dark][0]), float(grid[dark][len(grid[dark]) // 2])
    captures = pd.DataFrame({"time_s": [0.0, 10.0], "view_x": [1.0, 0.0], "view_y": [0.0, 1.0], "view_z": [0.0, 0.0]})
    rows = [  # time, true anomaly, position
        (5.0, lit_nu, (0, 0, 100)),  # before the last capture: not counted
        (20.0, lit_nu, (100, 0, 0)),  # not novel (the first capture's direction)
        (30.0, dark_nu, (0, 0, 100)),  # novel, in range, eclipsed
        (40.0, lit_nu, (0, 0, 400)),  # novel, out of range
        (50.0, lit_nu, (0, 0, -100)),  # open: would have succeeded
    ]
    dec = pd.DataFrame([{"time_s": t, "true_anomaly": a, "x": p[0], "y": p[1], "z": p[2]} for t, a, p in rows])
    out = capture_opportunities(env, dec, captures)
    assert out["states_after_last_capture"] == 4
    assert out["not_novel"] == 0.25 and out["eclipse"] == 0.25 and out["out_of_range"] == 0.25
    assert out["open"] == 1
    assert out["novel_in_range_eclipsed"] == 0.5  # of the two novel in-range states, one dark
    assert out["last_capture_orbit"] == pytest.approx(10.0 / period)
    prior = np.array([[0.0, 0.0, -1.0]])  # an earlier iteration's view: the open state is not novel now
    assert capture_opportunities(env, dec, captures, prior_views=prior)["open"] == 0
    with pytest.raises(KeyError, match="true_anomaly"):
        capture_opportunities(env, dec.drop(columns="true_anomaly"), captures)


def test_an_episode_without_any_capture_has_every_state_after_it(env):
    dec = pd.DataFrame({"time_s": [0.0, 10.0], "true_anomaly": [0.0, 0.01], "x": [0.0, 0.0], "y": [0.0, 0.0],
                        "z": [100.0, 100.0]})  # fmt: skip
    out = capture_opportunities(env, dec, pd.DataFrame())
    assert out["states_after_last_capture"] == 2 and out["not_novel"] == 0.0 and out["last_capture_orbit"] is None


def test_the_shortfall_message_says_why(env):
    from splatrl.stages.rollout import _after_text

    captures = pd.DataFrame({"time_s": [0.0], "view_x": [0.0], "view_y": [0.0], "view_z": [1.0]})
    dec = pd.DataFrame({"time_s": [5.0, 6.0], "true_anomaly": [0.0, 0.0], "x": [0.0, 0.0], "y": [0.0, 0.0],
                        "z": [100.0, 90.0]})  # fmt: skip
    text = _after_text(capture_opportunities(env, dec, captures))
    assert "of the 2 decision states after the last capture" in text and "0 were valid and novel" in text
    assert "100% looked at taken directions" in text
    assert _after_text(capture_opportunities(env, dec.iloc[:0], captures)) == "no decision state came after the last capture"
