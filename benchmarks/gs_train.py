"""Training speed of ``splatrl.gs.train.train``: ms per iteration and the projected stage time.

Runs a short training (no densification, so the Gaussian count stays at --gaussians) on either a
dataset folder (``--dataset``, e.g. the dataset stage's output) or synthetic teacher views at
128x128, and prints the steady-state ms per iteration (best of --repeats runs: the other core may
be busy) and what that means for --iterations.

    .venv/bin/python benchmarks/gs_train.py [--dataset DIR] [--gaussians 5000] [--steps 100]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from splatrl.gs.train import train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default=None, help="dataset folder (default: synthetic 128x128 views)")
    ap.add_argument("--gaussians", type=int, default=5000)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--appearance", default="sun", choices=["sun", "sh"])
    ap.add_argument("--iterations", type=int, default=5000, help="iterations to project the time for")
    args = ap.parse_args()
    if args.dataset:
        from splatrl.render.dataset import load_views

        views = load_views(args.dataset, "train")
        source = args.dataset
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from synthetic_gs import teacher_views  # the test fixture

        views = teacher_views(n_views=48, size=128, n_gaussians=2000, seed=0)
        source = "synthetic teacher views"
    cfg = dict(iterations=args.steps, init_points=args.gaussians, densify_from=10**9, appearance=args.appearance,
               sh_degree_interval=1, log_interval=args.steps // 2)
    best = float("inf")
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        _, curve = train(views, cfg, seed=0, progress=False)
        # the second half of the curve excludes start-up (init points, first-touch allocations)
        half = curve["elapsed_s"].iloc[-1] - curve["elapsed_s"].iloc[0]
        best = min(best, half / (args.steps - args.steps // 2))
        total = time.perf_counter() - t0
    print(f"{source}: {views.width}x{views.height}, {args.gaussians} Gaussians, appearance {args.appearance}, "
          f"torch ops on 1 thread, rasterizer on {torch.get_num_threads()}")
    print(f"  {best * 1e3:.1f} ms per iteration (last run {total:.1f} s for {args.steps} steps incl. set-up)")
    print(f"  -> {args.iterations} iterations at this size: {best * args.iterations / 60:.1f} min")


if __name__ == "__main__":
    main()
