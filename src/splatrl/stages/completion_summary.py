"""Stage ``completion_summary``: does the second Splat-RL iteration reach its budget on any
machine's floats?

The study (config section ``completion``, :func:`splatrl.pipeline.completion_jobs`) runs the chain
up to the iteration-2 rollout once per seed of ``completion.seeds`` and per float-level perturbation
of ``completion.perturb_ulp`` (``gs.init_perturb_ulp``: the coarse and refined models' initial
means moved by that many float32 ulps, which changes every model's bytes as another machine's
rounding does). Per run it reads

* ``gs_<run>``: the coarse GS model folder (its ``model.pt`` digest shows the perturbation changed
  the bytes; its held-out PSNR how much that moved a number a reader quotes),
* ``rollout1_<run>`` and ``rollout2_<run>``: the two Splat-RL rollouts (``metrics.json``),

where ``<run>`` is ``seed<s>_ulp<p|m><k>`` (ulp +k or -k). Writes ``completion.csv`` (one row per
run), ``completion.md`` (the counts, the runs short of the budget) and ``metrics.json``.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pandas as pd

from splatrl.core.io import write_json
from splatrl.core.stagefiles import METRICS_FILE, read_stage_json

COMPLETION_FILE = "completion.csv"
"""One row per run (:data:`COLUMNS`)."""
COMPLETION_MD = "completion.md"
RUN_RE = re.compile(r"^(gs|rollout1|rollout2)_seed(\d+)_ulp([pm])(\d+)$")
COLUMNS = ["seed", "perturb_ulp", "coarse_model_sha256", "coarse_psnr_in_cone", "coarse_psnr_out_cone",
           "captures_1", "captures_2", "captures_total", "budget_total", "complete", "event_2",
           "forced_2", "orbits_2"]  # fmt: skip


def run_role(role: str, seed: int, ulp: int) -> str:
    """The input role of one run's folder (``role`` is gs, rollout1 or rollout2)."""
    return f"{role}_seed{int(seed)}_ulp{'p' if ulp >= 0 else 'm'}{abs(int(ulp))}"


def _runs(inputs: dict[str, Path]) -> dict[tuple[int, int], dict[str, Path]]:
    runs: dict[tuple[int, int], dict[str, Path]] = {}
    for role, folder in inputs.items():
        m = RUN_RE.match(role)
        if not m:
            raise ValueError(f"completion_summary: input role {role!r} is not <gs|rollout1|rollout2>_seed<s>_ulp<p|m><k>")
        ulp = int(m.group(4)) * (1 if m.group(3) == "p" else -1)
        runs.setdefault((int(m.group(2)), ulp), {})[m.group(1)] = Path(folder)
    for (seed, ulp), parts in runs.items():
        missing = sorted({"gs", "rollout1", "rollout2"} - set(parts))
        if missing:
            raise KeyError(f"completion_summary: run seed {seed}, ulp {ulp:+d} lacks input(s) "
                           f"{[run_role(r, seed, ulp) for r in missing]}")  # fmt: skip
    if not runs:
        raise ValueError("completion_summary needs at least one run (completion.seeds is empty)")
    return runs


def _json(folder: Path) -> dict:
    return read_stage_json(Path(folder) / METRICS_FILE, f"the metrics of {folder}")


def completion_table(inputs: dict[str, Path]) -> pd.DataFrame:
    """One row per run (:data:`COLUMNS`), ordered by seed and perturbation."""
    from splatrl.gs.model import MODEL_FILE

    rows = []
    for (seed, ulp), parts in sorted(_runs(inputs).items()):
        gs = _json(parts["gs"])
        r1, r2 = _json(parts["rollout1"]), _json(parts["rollout2"])
        digest = hashlib.sha256((parts["gs"] / MODEL_FILE).read_bytes()).hexdigest()[:16]
        total, budget = int(r1["n_captures"]) + int(r2["n_captures"]), int(r1["budget"]) + int(r2["budget"])
        rows.append({"seed": seed, "perturb_ulp": ulp, "coarse_model_sha256": digest,
                     "coarse_psnr_in_cone": gs.get("psnr_in_cone"), "coarse_psnr_out_cone": gs.get("psnr_out_cone"),
                     "captures_1": int(r1["n_captures"]), "captures_2": int(r2["n_captures"]),
                     "captures_total": total, "budget_total": budget, "complete": total >= budget,
                     "event_2": r2["event"], "forced_2": int(r2.get("n_forced", 0)),
                     "orbits_2": float(r2["duration_orbits"])})  # fmt: skip
    return pd.DataFrame(rows, columns=COLUMNS)


def completion_markdown(table: pd.DataFrame) -> str:
    """``completion.md``: the per-run counts and one sentence on completion."""
    n, ok = len(table), int(table["complete"].sum())
    budget = int(table["budget_total"].max())
    lines = [f"# Iteration-2 completion: {ok} of {n} runs reached {budget} images", "",
             f"{table['seed'].nunique()} seed{'s' if table['seed'].nunique() != 1 else ''} x perturbations {sorted(table['perturb_ulp'].unique().tolist())} "
             "(gs.init_perturb_ulp: the initial Gaussian means moved by that many float32 ulps, which changes "
             "every model's bytes). Forced: iteration-2 captures taken under the rollout's completion rule.", "",
             "| seed | ulp | coarse model sha256 | PSNR in cone [dB] | iteration 1 | iteration 2 | total | event | forced | orbits |",
             "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in table.itertuples(index=False):
        total = f"{r.captures_total}" if r.complete else f"**{r.captures_total} of {r.budget_total}**"
        lines.append(f"| {r.seed} | {r.perturb_ulp:+d} | `{r.coarse_model_sha256}` | {r.coarse_psnr_in_cone:.3f} | "
                     f"{r.captures_1} | {r.captures_2} | {total} | {r.event_2} | {r.forced_2} | {r.orbits_2:.2f} |")  # fmt: skip
    short = table[~table["complete"]]
    lines += ["", ("Short of the budget: " + "; ".join(f"seed {r.seed} ulp {r.perturb_ulp:+d} ({r.captures_total} of "
                                                         f"{r.budget_total})" for r in short.itertuples(index=False)) + ".")
              if len(short) else f"Every run reached {budget} images."]  # fmt: skip
    same = table.groupby("seed")["coarse_model_sha256"].nunique()
    if (same < table.groupby("seed").size()).any():
        lines += ["", "Warning: some seed's perturbations gave identical coarse models; they are not independent runs."]
    return "\n".join(lines) + "\n"


RECORD_GLOB = "seed*.csv"
RECORD_SUMMARY = COMPLETION_MD  # a record folder's summary, as the stage's


def read_completion_record(folder: Path) -> pd.DataFrame:
    """The rows of a completion record in the repository (``docs/results/oracle_depth/completion``): every
    ``seed*.csv`` (one seed's rows of ``completion.csv``, committed as each seed finished), in
    seed and perturbation order."""
    files = sorted(Path(folder).glob(RECORD_GLOB))
    if not files:
        raise FileNotFoundError(f"{folder}: no {RECORD_GLOB} rows of a completion record")
    table = pd.concat([pd.read_csv(f) for f in files], ignore_index=True)
    missing = [c for c in COLUMNS if c not in table.columns]
    if missing:
        raise KeyError(f"{folder}: record rows lack column(s) {missing}")
    table["complete"] = table["complete"].astype(bool)
    return table[COLUMNS].sort_values(["seed", "perturb_ulp"]).reset_index(drop=True)


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage completion_summary (see the module docstring)."""
    table = completion_table(inputs)
    out = Path(out)
    table.to_csv(out / COMPLETION_FILE, index=False, float_format="%.6g")
    (out / COMPLETION_MD).write_text(completion_markdown(table))
    write_json(out / METRICS_FILE, {"runs": int(len(table)), "complete": int(table["complete"].sum()),
                                    "budget_total": int(table["budget_total"].max()),
                                    "captures_total": table["captures_total"].tolist()})  # fmt: skip
