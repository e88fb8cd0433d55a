"""What one Snakemake job costs beside its stage: the ``splatrl <stage> --job`` process's CPU
outside the stage's own timer (``stage_cpu_s`` of ``timings.json``): interpreter start, imports,
the runner's checks and manifest, and the exit.

Plans ``config/tiny.yaml`` into a temporary results folder, builds the jobs' upstream once, then
runs each job of ``--stages`` ``--repeats`` times in a fresh process, alternating two ways:

* ``splatrl``: the command as Snakemake calls it (:func:`splatrl.cli.entry`: a completed job ends
  with ``os._exit``, skipping the interpreter's teardown);
* ``teardown``: the same job through :func:`splatrl.cli.main` and a normal ``sys.exit``.

It prints, per stage and way, the median process wall and CPU (user + system, from the child's
rusage), the stage's own CPU and their difference, the overhead per job. Run it on a quiet
machine; a default run has 46 to 57 such jobs (``splatrl plan``)::

    .venv/bin/python benchmarks/job_overhead.py [--stages target dataset rollout] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
from splatrl.pipeline import all_jobs, load_config, ordered, plan, run_spec

ROOT = Path(__file__).resolve().parents[1]
WAYS = {
    "splatrl": [sys.executable, "-c", "from splatrl.cli import entry; entry()"],
    "teardown": [sys.executable, "-c", "import sys; from splatrl.cli import main; sys.exit(main())"],
}


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_once(way: str, stage: str, spec: dict, threads: int) -> dict:
    """One job in a fresh process: its wall and CPU, and the stage's own CPU from timings.json."""
    out = Path(spec["out"])
    shutil.rmtree(out, ignore_errors=True)
    c0, t0 = _child_cpu(), time.perf_counter()
    subprocess.run([*WAYS[way], stage, "--job", json.dumps(spec), "--threads", str(threads)], check=True,
                   stdout=subprocess.DEVNULL, cwd=ROOT)  # fmt: skip
    wall, cpu = time.perf_counter() - t0, _child_cpu() - c0
    stage_cpu = json.loads((out / "timings.json").read_text())["stage_cpu_s"]
    return {"wall": wall, "cpu": cpu, "stage_cpu": stage_cpu, "overhead": cpu - stage_cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stages", nargs="+", default=["target", "dataset", "rollout"],
                    help="stages whose first job of config/tiny.yaml is timed (default: target dataset rollout)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="--threads of each job (Snakemake passes 1 or the cores)")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    cfg = load_config([ROOT / "config" / "config.yaml", ROOT / "config" / "tiny.yaml"])
    jobs = plan(cfg)
    every = all_jobs(jobs)
    with tempfile.TemporaryDirectory(prefix="splatrl-job-overhead-") as tmp:
        results = Path(tmp) / "results"
        print(f"config/tiny.yaml into {results}; {args.repeats} runs per stage and way, alternating")
        print(f"{'stage':14s} {'way':9s} {'wall_s':>7s} {'cpu_s':>7s} {'stage_cpu_s':>11s} {'overhead_s':>10s}")
        for stage in args.stages:
            mine = sorted((j for j in every.values() if j.stage == stage), key=lambda j: j.key)
            if not mine:
                raise SystemExit(f"job_overhead: config/tiny.yaml plans no job of stage {stage!r}")
            job = mine[0]
            for dep in ordered(job)[:-1]:
                if not dep.path(results).exists():
                    run_spec(dep.spec(results))
            spec = job.spec(results)
            runs: dict[str, list[dict]] = {w: [] for w in WAYS}
            for _ in range(args.repeats):
                for way in WAYS:
                    runs[way].append(run_once(way, stage, spec, args.threads))
            for way, rs in runs.items():
                med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
                print(f"{stage:14s} {way:9s} {med['wall']:7.2f} {med['cpu']:7.2f} {med['stage_cpu']:11.2f} "
                      f"{med['overhead']:10.2f}")  # fmt: skip
            saved = statistics.median(r["overhead"] for r in runs["teardown"]) - statistics.median(
                r["overhead"] for r in runs["splatrl"])
            print(f"{stage:14s} the command's exit saves {saved:.2f} CPU-s per job")


if __name__ == "__main__":
    main()
