"""Ground-truth renderer throughput: images/s at 128x128 with shadow rays (one process).

    python benchmarks/render.py [--size 128] [--n 300] [--threads 1]
"""

import argparse
import time

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
import numpy as np

from splatrl.config import default_config
from splatrl.render import GroundTruthRenderer, fibonacci_sphere, look_at
from splatrl.target import TargetConfig, build_target


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--threads", type=int, default=1, help="open3d ray-casting threads (0 = all cores)")
    args = ap.parse_args()
    target = build_target(TargetConfig.default())
    r = GroundTruthRenderer(target, threads=args.threads, **default_config()["render"])
    dirs = fibonacci_sphere(args.n)
    cams = [look_at(d, 20.0, target.radius, args.size, args.size) for d in dirs]
    sun = np.array([0.6, 0.8, 0.0])
    r.render(*cams[0], args.size, args.size, sun)  # warm-up
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for vm, K in cams:
            r.render(vm, K, args.size, args.size, sun)
        best = min(best, time.perf_counter() - t0)
    print(
        f"render {args.size}x{args.size} shadows, {args.threads} thread(s): "
        f"{args.n / best:.0f} images/s ({1e3 * best / args.n:.2f} ms/image)"
    )


if __name__ == "__main__":
    main()
