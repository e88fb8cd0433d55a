"""A seed sweep run one seed at a time and recorded after each seed, so that a run cut short leaves
a record of every seed it finished (``splatrl record`` is incremental) and a later session, at the
same commit, resumes where the record stops.

Per seed, in order: Snakemake the seed's Table 1 job of the sweep's plan (the whole experiment of
that seed), then the capture-points interaction of ``capture_points_study.py`` (coverage-31 and
Splat-RL-31 refined under ``refine.capture_points`` sfm, depth and none on the same rollouts: only
refine, mesh and metrics run), then record both: the sweep by ``splatrl record sweep`` into
``--record``, the interaction by ``capture_points_study.py collect`` into ``--interaction`` (its rows
for every seed finished so far).

    python workflow/scripts/sweep_by_seed.py --seeds 0 1 ... 19 --record docs/results/sweep \\
        --interaction docs/results/capture_points_interaction [--cores 2]

Seeds already finished in ``results/`` cost a plan each (Snakemake finds nothing to do).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SWEEP_CONFIG = ROOT / "config" / "sweep.yaml"


def _sweep_jobs() -> dict:
    from splatrl.pipeline import load_config, plan

    cfg = load_config([ROOT / "config" / "config.yaml", SWEEP_CONFIG])
    return plan(cfg)["sweep_summary"].inputs


def _run(cmd: list[str], label: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {label}: {' '.join(cmd)}", flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", required=True)
    ap.add_argument("--record", type=Path, required=True, help="the sweep's record folder")
    ap.add_argument("--interaction", type=Path, required=True, help="the capture-points interaction's record folder")
    ap.add_argument("--cores", type=int, default=2)
    a = ap.parse_args()
    inputs = _sweep_jobs()
    unknown = [s for s in a.seeds if f"table1_seed{s}" not in inputs]
    if unknown:
        raise SystemExit(f"sweep_by_seed: seeds {unknown} are not in {SWEEP_CONFIG}'s sweep.seeds")
    py, study = sys.executable, str(ROOT / "workflow" / "scripts" / "capture_points_study.py")
    done = []
    for seed in a.seeds:
        job = inputs[f"table1_seed{seed}"]
        _run([py, "-m", "snakemake", str(Path("results") / job.stage / job.key), "--cores", str(a.cores),
              "--configfile", str(SWEEP_CONFIG)], f"seed {seed}: the experiment")  # fmt: skip
        _run([py, study, "run", "--seeds", str(seed), "--cores", str(a.cores)], f"seed {seed}: the interaction")
        done.append(seed)
        _run([str(Path(py).parent / "splatrl"), "record", "sweep", "--configfile", str(SWEEP_CONFIG), "--to", str(a.record)],
             f"seed {seed}: record the sweep")  # fmt: skip
        _run([py, study, "collect", "--to", str(a.interaction), "--seeds", *map(str, done)],
             f"seed {seed}: record the interaction")  # fmt: skip


if __name__ == "__main__":
    main()
