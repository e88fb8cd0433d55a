"""Pipeline timings: wall time and peak memory per stage of the last run, from Snakemake's benchmarks.

    python benchmarks/pipeline.py [--configfile OVERLAY ...] [--results results] [--jobs]
    python benchmarks/pipeline.py --configfile config/quick.yaml        # the seed sweep's jobs

Every rule writes ``results/benchmarks/<stage>/<key>.tsv`` (Snakemake's benchmark format: columns
``s`` [wall seconds], ``h:m:s``, ``max_rss`` [MB], ``max_vms``, ``max_uss``, ``max_pss``,
``io_in``, ``io_out``, ``mean_load``, ``cpu_time``; one row per repeat, rewritten when the job
runs again). This script takes the jobs of the current plan (:func:`splatrl.pipeline.plan` of
``config/config.yaml`` plus the overlays, so the same keys Snakemake uses), reads each job's file
and prints per stage: jobs planned, jobs with a benchmark, summed and largest wall time [s], summed
CPU time [s] and peak ``max_rss`` [MB]; then the totals. "span" is the elapsed time from the first
job's start to the last job's end, from the files' modification times (end) minus their wall
time (start): with parallel jobs it is below the summed wall time. A job's CPU time is the larger
of the benchmark's ``cpu_time`` and the stage's own ``stage_cpu_s`` (``results/<stage>/<key>/
timings.json``, written by the runner: every thread's user + system time while the stage ran).
Both are lower bounds: Snakemake samples ``cpu_time`` with psutil at intervals, so a job's last
interval is lost (a 35 s job can show 15 s), and the stage's own figure leaves out the job's
process start and imports. "utilisation" is the summed CPU time over ``--cores`` × span (1.0:
every core busy from the first job's start to the last job's end), and "concurrency" gives the share of the span during which 0, 1, 2, ... jobs ran (from
the same start and end times). Jobs without a file (not run yet, or run by the CLI without
Snakemake) are counted as missing. ``--jobs`` lists every job.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]


def read_benchmark(path: Path) -> dict | None:
    """The last row of one benchmark file as {wall_s, cpu_s, max_rss_mb, end}; None if absent.
    ``end`` is the file's modification time [s since the epoch]."""
    if not path.is_file():
        return None
    table = pd.read_csv(path, sep="\t")
    missing = [c for c in ("s", "max_rss") if c not in table.columns]
    if missing or table.empty:
        raise ValueError(f"{path} is not a Snakemake benchmark file (columns s, max_rss, ...): missing {missing or 'rows'}")
    row = table.iloc[-1]
    num = lambda c: float(pd.to_numeric(row.get(c), errors="coerce"))  # noqa: E731  ('-' where not measured)
    return {"wall_s": num("s"), "cpu_s": num("cpu_time"), "max_rss_mb": num("max_rss"), "end": path.stat().st_mtime}


def plan_time(cfg: dict) -> tuple[int, float]:
    """(jobs, seconds) of planning ``cfg`` (:func:`splatrl.pipeline.plan`, source digests included),
    in this process after the imports: the part of every Snakemake start that the package owns."""
    import time

    from splatrl.pipeline import all_jobs, plan

    t0 = time.perf_counter()
    n = len(all_jobs(plan(cfg)))
    return n, time.perf_counter() - t0


def stage_cpu(folder: Path) -> float:
    """``stage_cpu_s`` of a stage folder's ``timings.json`` (NaN where absent: an older runner)."""
    import json

    from splatrl.core.io import TIMINGS_FILE

    path = folder / TIMINGS_FILE
    if not path.is_file():
        return float("nan")
    return float(json.loads(path.read_text()).get("stage_cpu_s", float("nan")))


def collect(cfg: dict, results: Path) -> pd.DataFrame:
    """One row per job of the plan of ``cfg``: stage, key, wall_s, cpu_s (the larger of the
    benchmark's and the stage's own figure), max_rss_mb, end (NaN where the job has no benchmark
    file)."""
    from splatrl.pipeline import all_jobs, plan

    rows = []
    for (stage, key), job in sorted(all_jobs(plan(cfg)).items()):
        b = read_benchmark(results / "benchmarks" / stage / f"{key}.tsv")
        if b is not None:
            known = [v for v in (b["cpu_s"], stage_cpu(job.path(results))) if v == v]  # not NaN
            b["cpu_s"] = max(known) if known else float("nan")
        rows.append({"stage": stage, "key": key, **(b or {"wall_s": float("nan"), "cpu_s": float("nan"),
                                                           "max_rss_mb": float("nan"), "end": float("nan")})})  # fmt: skip
    return pd.DataFrame(rows)


def stage_table(jobs: pd.DataFrame) -> pd.DataFrame:
    """Per stage: jobs, measured, wall_sum_s, wall_max_s, cpu_sum_s, peak_rss_mb (stages in the
    order of their first job's end, i.e. roughly pipeline order)."""
    g = jobs.groupby("stage")
    out = pd.DataFrame({
        "jobs": g.size(), "measured": g["wall_s"].count(), "wall_sum_s": g["wall_s"].sum(),
        "wall_max_s": g["wall_s"].max(), "cpu_sum_s": g["cpu_s"].sum(), "peak_rss_mb": g["max_rss_mb"].max(),
        "first_end": g["end"].min(),
    })  # fmt: skip
    return out.sort_values("first_end").drop(columns="first_end")


def concurrency(measured: pd.DataFrame) -> dict[int, float]:
    """Share of the span from the first job's start to the last job's end during which k jobs ran,
    per k (the jobs' intervals are [end - wall_s, end])."""
    events = sorted([(e - w, 1) for e, w in zip(measured["end"], measured["wall_s"])]
                    + [(e, -1) for e in measured["end"]])  # fmt: skip
    share: dict[int, float] = {}
    running, last = 0, events[0][0]
    for t, step in events:
        share[running] = share.get(running, 0.0) + (t - last)
        running, last = running + step, t
    span = events[-1][0] - events[0][0]
    return {k: v / span for k, v in sorted(share.items()) if v > 1e-3 * span} if span > 0 else {}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--base", type=Path, default=ROOT / "config" / "config.yaml", help="base config")
    p.add_argument("--configfile", type=Path, action="append", default=[], help="overlay (repeatable)")
    p.add_argument("--results", type=Path, default=Path("results"), help="results root (default: results)")
    p.add_argument("--jobs", action="store_true", help="also list every job")
    p.add_argument("--cores", type=int, default=2, help="cores of the run, for the utilisation (default 2)")
    args = p.parse_args(argv)
    from splatrl.validation import load_config

    cfg = load_config([args.base, *args.configfile])
    n_planned, plan_s = plan_time(cfg)
    print(f"plan: {n_planned} jobs in {plan_s:.2f} s")
    jobs = collect(cfg, args.results)
    if jobs["wall_s"].notna().sum() == 0:
        print(f"no benchmark files of this plan's {len(jobs)} jobs under {args.results / 'benchmarks'}", file=sys.stderr)
        return 1
    table = stage_table(jobs)
    pd.set_option("display.width", 160)
    print(table.to_string(float_format=lambda v: f"{v:.1f}"))
    measured = jobs.dropna(subset=["wall_s"])
    span = float((measured["end"]).max() - (measured["end"] - measured["wall_s"]).min())
    print(f"\ntotal: {len(jobs)} jobs, {len(measured)} with a benchmark ({len(jobs) - len(measured)} missing); "
          f"summed wall {measured['wall_s'].sum():.1f} s ({measured['wall_s'].sum() / 60:.1f} min), "
          f"summed CPU {measured['cpu_s'].sum():.1f} s, span {span:.1f} s ({span / 60:.1f} min), "
          f"peak RSS {measured['max_rss_mb'].max():.0f} MB")  # fmt: skip
    if span > 0:
        print(f"utilisation: {measured['cpu_s'].sum() / (args.cores * span):.1%} of {args.cores} cores over the span; "
              "concurrency: " + ", ".join(f"{k} jobs {v:.0%}" for k, v in concurrency(measured).items()))  # fmt: skip
    if args.jobs:
        print()
        print(jobs.drop(columns="end").to_string(index=False, float_format=lambda v: f"{v:.1f}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
