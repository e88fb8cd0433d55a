"""Forward+backward time per iteration of ``splatrl.gs.raster.rasterize``, cpu vs torch backends.

Scenes: random Gaussians filling a ~1 m sphere (the target's size), seen by a zoom camera framed on
it as in the dataset, at 5k Gaussians / 128x128 and 30k / 160x160. Prints ms per iteration (best of
the repeats, since the other core may be busy) and the speed-up.

    .venv/bin/python benchmarks/raster.py [--repeats 10] [--torch-repeats 2] [--threads 2]
"""

from __future__ import annotations

import argparse
import time

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
import torch

from splatrl.gs.raster import num_threads, rasterize, set_num_threads
from splatrl.render.camera import look_at


def scene(n: int, seed: int = 0):
    """n Gaussians inside the unit sphere with scales giving a ~50 % covered image (like a trained model)."""
    g = torch.Generator().manual_seed(seed)
    d = torch.randn(n, 3, generator=g)
    means = d / d.norm(dim=1, keepdim=True) * torch.rand(n, 1, generator=g) ** (1 / 3) * 0.9
    quats = torch.randn(n, 4, generator=g)
    scales = torch.exp(torch.randn(n, 3, generator=g) * 0.5 - 4.0) * (5000 / n) ** 0.5
    opacities = torch.rand(n, generator=g) * 0.9 + 0.05
    colors = torch.rand(n, 3, generator=g)
    return means, quats, scales, opacities, colors


def time_backend(backend: str, n: int, size: int, repeats: int) -> float:
    """Best wall time [ms] of one forward + backward pass."""
    params = [t.requires_grad_(True) for t in scene(n)]
    viewmat, K = look_at([0.4, -0.8, 0.45], 6.0, 1.0, size, size)
    best = float("inf")
    for _ in range(repeats + 1):  # first pass warms caches and the thread pool
        for p in params:
            p.grad = None
        t0 = time.perf_counter()
        out = rasterize(*params, viewmat, K, size, size, backend=backend)
        loss = out["rgb"].square().sum() + out["depth"].sum() + out["alpha"].sum()
        loss.backward()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--torch-repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=None, help="torch threads, which the C kernels follow (default: torch's)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"threads: torch {torch.get_num_threads()}, C kernels' default {num_threads()}")
    for n, size in ((5000, 128), (30000, 160)):
        cpu = time_backend("cpu", n, size, args.repeats)
        ref = time_backend("torch", n, size, args.torch_repeats)
        print(f"N={n:6d} {size}x{size}: cpu {cpu:8.2f} ms/iter   torch {ref:9.1f} ms/iter   speed-up {ref / cpu:6.1f}x")
    # thread scaling of the C part alone (projection etc. stay on torch's threads)
    for threads in (1, 2):
        set_num_threads(threads)
        print(f"N=  5000 128x128: cpu with {threads} rasterizer thread(s): {time_backend('cpu', 5000, 128, args.repeats):.2f} ms/iter")
    set_num_threads(0)


if __name__ == "__main__":
    main()
