"""Stage ``rollout``: one deterministic evaluation episode of a trained policy, its 31 real captures
rendered and measured (variant ``kind`` "splatrl" | "coverage", ``iteration`` 1 | 2).

Start: iteration 1 starts both policies from the same initial state and true anomaly, the env's
random start drawn with reset seed = the config's ``seed`` (recorded in ``metrics.json``).
Iteration 2 (input ``previous``, the first rollout) continues from where the first ended (state,
true anomaly, time) with the first rollout's view directions in its novelty buffer.

Completion rule (:class:`splatrl.rl.config.RolloutConfig`, the same for every policy): when the
budget is not used by the env's time limit, the episode goes on for ``extra_orbits`` more orbits
with the capture command forced on; such captures have ``forced = 1``. If 31 successful captures
still do not come, the stage records the shortfall or fails (``rollout.shortfall``) and says why:
``metrics.json``'s ``after_last_capture`` (:func:`splatrl.rl.opportunities.capture_opportunities`)
gives, over the decision states after the last capture, the fractions out of range, eclipsed and not
novel, and the states where a capture would have succeeded. It never pads the set.

Inputs: ``policy``, ``gs`` (the GS model the policy planned with: pre-capture PSNR), ``target``,
``dataset``, ``reward_model`` (Splat-RL), optional ``previous``.
Outputs: the capture set (see :mod:`splatrl.rl.captures`), ``decisions.csv``, ``trajectory.csv``,
``attempts.csv`` (every capture request), ``metrics.json``.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd

from splatrl.core.io import write_json
from splatrl.core.stagefiles import METRICS_FILE, read_stage_json
from splatrl.core.variants import RolloutVariant
from splatrl.env.config import EnvConfig
from splatrl.rl.captures import capture_set_summary, write_capture_set
from splatrl.rl.config import RolloutConfig
from splatrl.rl.opportunities import capture_opportunities
from splatrl.rl.rollouts import ATTEMPTS_FILE, DECISIONS_FILE, TRAJECTORY_COLUMNS, TRAJECTORY_FILE

VEL = TRAJECTORY_COLUMNS[-3:]  # ("vx", "vy", "vz")


def _policy_with_completion_rule(model, env, time_limit_s: float, sampled: bool = False):
    """Deterministic policy actions; after ``time_limit_s`` the capture command is forced on and,
    when ``sampled``, actions are drawn from the policy's distribution (torch's generator: the
    caller seeds it) instead of its mean."""

    def act(obs):
        late = env.time_s >= time_limit_s
        action, _ = model.predict(obs, deterministic=not (sampled and late))
        action = np.array(action, dtype=np.float64)
        if late:
            action[4] = 1.0
        return action

    return act


def check_budget(n_ok: int, budget: int, shortfall: str, why: str) -> None:
    """The shortfall rule (:attr:`RolloutConfig.shortfall`) for a rollout with ``n_ok`` of
    ``budget`` captures: raise RuntimeError(``why``) under ``fail`` or with no capture at all;
    under ``record`` print a warning and return (the stage writes what it got)."""
    if n_ok >= budget:
        return
    if shortfall == "fail" or n_ok == 0:
        raise RuntimeError(f"{why}; no capture set is written (rollout.shortfall: {shortfall})")
    print(f"warning: {why}; rollout.shortfall is 'record': writing the {n_ok} captures", flush=True)


def _after_text(after: dict) -> str:
    """One sentence of :func:`capture_opportunities`'s result for the shortfall message."""
    if not after["states_after_last_capture"]:
        return "no decision state came after the last capture"
    eclipsed = after["novel_in_range_eclipsed"]
    return (f"of the {after['states_after_last_capture']} decision states after the last capture "
            f"(orbit {after['last_capture_orbit']:.2f}), {after['open']} were valid and novel; "
            f"{after['not_novel']:.0%} looked at taken directions, {after['eclipse']:.0%} were eclipsed, "
            f"{after['out_of_range']:.0%} out of range"
            + ("" if eclipsed is None else f"; {eclipsed:.0%} of the novel in-range states were eclipsed"))


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    from stable_baselines3 import PPO

    from splatrl.env.rollout import run_episode
    from splatrl.gs.model import MODEL_FILE, GaussianModel
    from splatrl.rl.train import POLICY_FILE, policy_env_factory
    from splatrl.target import load_target

    variant = RolloutVariant.from_cfg(cfg)
    kind, iteration = variant.kind, variant.iteration
    rcfg = RolloutConfig.from_dict(cfg["rollout"])
    ecfg = EnvConfig.from_dict(cfg["env"])
    seed = int(cfg["seed"])
    long_cfg = copy.deepcopy(cfg)
    long_cfg.setdefault("env", {})["max_orbits"] = ecfg.max_orbits + rcfg.extra_orbits
    env = policy_env_factory(long_cfg, kind, inputs)()
    limit_s = ecfg.max_orbits * env.period_s
    model = PPO.load(Path(inputs["policy"]) / POLICY_FILE, device="cpu")
    t_offset, dv_offset, options, reset_seed = 0.0, 0.0, None, seed
    if iteration > 1:
        if "previous" not in inputs:
            raise KeyError(f"rollout iteration {iteration} needs input 'previous' (the earlier rollout)")
        prev = read_stage_json(Path(inputs["previous"]) / METRICS_FILE, "the earlier rollout's metrics",
                               ("final_state", "final_true_anomaly", "end_time_s", "delta_v_total"))
        # policy_env_factory gave the env the previous rollout's views (input "previous") as the
        # novelty buffer every episode starts with; the episode continues from its final state.
        options = {"state": prev["final_state"], "true_anomaly": prev["final_true_anomaly"]}
        t_offset, dv_offset, reset_seed = prev["end_time_s"], prev["delta_v_total"], None
    sampled = rcfg.completion_actions == "sampled"
    if sampled:
        import torch

        torch.manual_seed(seed)  # the sampled completion actions are reproducible
    res = run_episode(env, _policy_with_completion_rule(model, env, limit_s, sampled), seed=reset_seed, options=options,
                      deterministic=True, dense_dt_s=rcfg.dense_dt_s)  # fmt: skip
    dec = res.decisions
    attempts = res.captures
    ok = attempts[attempts["success"].astype(bool)] if len(attempts) else attempts
    # On the files' clock (from the first rollout's start, as decisions.csv and captures.csv); an
    # earlier iteration's views count for novelty: policy_env_factory gave the env them.
    after = capture_opportunities(env, dec.assign(time_s=dec["time_s"] + t_offset),
                                  ok.assign(time_s=ok["time_s"] + t_offset), env.default_prior_views)  # fmt: skip
    if len(ok) < ecfg.budget:
        check_budget(len(ok), ecfg.budget, rcfg.shortfall,
                     f"rollout[{kind}, iteration {iteration}]: the policy made {len(ok)} of {ecfg.budget} successful "
                     f"captures before the episode ended by '{res.event}' at "
                     f"{res.decisions['time_s'].iloc[-1] / env.period_s:.2f} orbits (time limit {ecfg.max_orbits} "
                     f"orbits + {rcfg.extra_orbits} with forced captures); {_after_text(after)}")  # fmt: skip
    dv_steps = np.linalg.norm(dec[["dv_x", "dv_y", "dv_z"]].to_numpy(), axis=1)
    dv_before = np.concatenate([[0.0], np.cumsum(dv_steps)])[ok["step"].to_numpy()]  # the capture precedes the burn
    pos = ok[["x", "y", "z"]].to_numpy()
    captures = pd.DataFrame({
        "step": ok["step"].to_numpy(), "time_s": ok["time_s"].to_numpy() + t_offset,
        "true_anomaly": ok["true_anomaly"].to_numpy(), "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2],
        "range_m": np.linalg.norm(pos, axis=1),
        **{c: ok[c].to_numpy() for c in ("view_x", "view_y", "view_z", "sun_x", "sun_y", "sun_z")},
        "reward_seen": ok["reward"].to_numpy(), "delta_v_used": dv_before + dv_offset,
        "forced": (ok["time_s"].to_numpy() >= limit_s).astype(int),
    })  # fmt: skip
    out = Path(out)
    gs = GaussianModel.load(Path(inputs["gs"]) / MODEL_FILE)
    table = write_capture_set(out, captures, load_target(inputs["target"]), cfg["render"], Path(inputs["dataset"]), gs)
    dec = dec.assign(time_s=dec["time_s"] + t_offset)
    dec.to_csv(out / DECISIONS_FILE, index=False, float_format="%.9g")
    traj = pd.DataFrame(res.dense, columns=list(TRAJECTORY_COLUMNS))
    traj.assign(time_s=traj["time_s"] + t_offset).to_csv(out / TRAJECTORY_FILE, index=False, float_format="%.9g")
    attempts.assign(time_s=attempts["time_s"] + t_offset).to_csv(out / ATTEMPTS_FILE, index=False, float_format="%.9g")
    end_s = float(dec["time_s"].iloc[-1] + dec["tau"].iloc[-1])
    first = dec.iloc[0]
    write_json(out / METRICS_FILE, {
        "kind": kind, "iteration": iteration, "seed": seed, "event": res.event,
        "n_captures": int(len(table)), "budget": int(ecfg.budget), "shortfall": int(ecfg.budget - len(table)),
        "n_requests": int(len(attempts)), "n_decisions": int(len(dec)),
        "delta_v_used": res.delta_v_used, "delta_v_total": res.delta_v_used + dv_offset,
        "start_time_s": t_offset, "end_time_s": end_s, "duration_s": end_s - t_offset,
        "duration_orbits": (end_s - t_offset) / env.period_s,
        "initial_state": first[["x", "y", "z", *VEL]].to_numpy(float).tolist(),
        "initial_true_anomaly": float(first["true_anomaly"]),
        "final_state": res.final_state.tolist(), "final_true_anomaly": float(env.true_anomaly),
        "total_reward": res.total_reward, "completion_rule": {"time_limit_orbits": ecfg.max_orbits,
                                                              "extra_orbits": rcfg.extra_orbits},
        **capture_set_summary(table),
        "after_last_capture": after,
    })  # fmt: skip
