"""Training speed of ``splatrl.gs.train.train``: ms per iteration, its per-part breakdown, and the
projected stage time.

Runs a short training (densification off, so the Gaussian count stays at --gaussians) on either a
dataset folder (``--dataset``, e.g. the dataset stage's output) or synthetic teacher views at
128x128, and prints the steady-state ms per iteration (best of --repeats runs: the other core may
be busy) and what that means for --iterations.

Then the same iteration is run part by part (appearance, rasterize, loss, optimiser, densification
statistics and hook), each forward and backward timed on its own: the backward is cut at the
part boundaries (the next part's input is a detached leaf whose gradient is fed back by hand), so
the parts add up to a little more than the training loop (extra autograd-engine calls).

With ``--busy N`` it first starts N busy-loop processes (nice 0, one core each) that run for the
whole measurement: the C kernels' behaviour on a machine whose other cores are taken. Several
``--threads`` values are measured one after the other under the same conditions, e.g. 1 against
2 threads beside one busy core:

    .venv/bin/python benchmarks/gs_train.py [--dataset DIR] [--gaussians 5000] [--steps 100]
    .venv/bin/python benchmarks/gs_train.py --gaussians 5000 --threads 1 2 --busy 1
"""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
import time
from pathlib import Path

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
import numpy as np
import torch

from splatrl.gs import raster
from splatrl.gs.config import GSConfig
from splatrl.gs.train import Densifier, initial_model, make_optimizer, photometric_loss, train

PARTS = ("appearance fwd", "appearance bwd", "rasterize fwd", "rasterize bwd", "loss fwd+bwd", "optimiser",
         "densification")


def breakdown(views, cfg: GSConfig, steps: int, seed: int = 0) -> dict:
    """Seconds per iteration of each of :data:`PARTS` (sum over the second half of ``steps``
    iterations of the training step, one random lit view each, at the full SH degree)."""
    with raster.render_threads(cfg.threads):
        rng = np.random.default_rng(seed)
        model, extent = initial_model(views, cfg, rng)
        model.active_sh_degree = model.sh_degree
        opt = make_optimizer(model, cfg, extent)
        densifier = Densifier(cfg, extent, model.num_gaussians)
        gen = torch.Generator().manual_seed(seed)
        images = torch.as_tensor(views.images)
        lit = np.nonzero(~np.asarray(views.eclipse, dtype=bool))[0]
        W, H = views.width, views.height
        total = dict.fromkeys(PARTS, 0.0)
        for it in range(1, steps + 1):
            i = int(rng.choice(lit))
            vm, K = torch.as_tensor(views.viewmats[i]), torch.as_tensor(views.Ks[i])
            sun = torch.as_tensor(views.sun_dirs[i])
            cam_center = -vm[:3, :3].T @ vm[:3, 3]
            t = [time.perf_counter()]
            colors = model.colors(cam_center, sun)
            t.append(time.perf_counter())
            leaf_colors = colors.detach().requires_grad_()
            out = raster.rasterize(model.means, model.quats, model.scales, model.opacities, leaf_colors, vm, K, W, H,
                                   backend=model.backend, depth=False)  # as training renders
            out["means2d"].retain_grad()
            t.append(time.perf_counter())
            rgb = out["rgb"].detach().requires_grad_()
            loss, _ = photometric_loss(rgb, images[i], cfg.ssim_lambda)
            loss.backward()
            t.append(time.perf_counter())
            out["rgb"].backward(rgb.grad)
            t.append(time.perf_counter())
            colors.backward(leaf_colors.grad)
            t.append(time.perf_counter())
            opt.step()
            opt.zero_grad(set_to_none=True)
            t.append(time.perf_counter())
            densifier.observe(out, W, H)
            densifier.step(model, opt, it, gen)
            t.append(time.perf_counter())
            if it > steps // 2:
                dt = np.diff(t)
                for name, k in zip(PARTS, (0, 4, 1, 3, 2, 5, 6)):
                    total[name] += dt[k]
    n = steps - steps // 2
    return {name: v / n for name, v in total.items()}


def gs_config(**changes) -> GSConfig:
    """The default GS section with ``changes`` (``GSConfig.from_dict`` of the changes alone on
    commits before typed sections lost their defaults, so this script measures those too)."""
    return GSConfig.default(**changes) if hasattr(GSConfig, "default") else GSConfig.from_dict(changes)


@contextlib.contextmanager
def busy_loops(n: int):
    """``n`` processes spinning in a Python loop (nice 0) for the duration of the block."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        time.sleep(0.5 if n else 0.0)  # let them start spinning before anything is timed
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def per_iteration(views, cfg: GSConfig, steps: int, repeats: int) -> tuple[float, float]:
    """Best steady-state seconds per iteration of ``repeats`` trainings (the second half of each
    run's curve excludes start-up: init points, first-touch allocations), and the last run's total."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        _, curve = train(views, cfg, seed=0, progress=False)
        half = curve["elapsed_s"].iloc[-1] - curve["elapsed_s"].iloc[0]
        best = min(best, half / (steps - steps // 2))
        total = time.perf_counter() - t0
    return best, total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default=None, help="dataset folder (default: synthetic 128x128 views)")
    ap.add_argument("--gaussians", type=int, default=5000)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--appearance", default="sun", choices=["sun", "sh"])
    ap.add_argument("--backend", default="auto", choices=list(raster.BACKENDS))
    ap.add_argument("--threads", type=int, nargs="+", default=[0],
                    help="gs.threads: C kernel threads (0: torch's count); several values are measured in turn")
    ap.add_argument("--busy", type=int, default=0, help="busy-loop processes to run beside the measurement")
    ap.add_argument("--no-breakdown", action="store_true", help="only the ms per iteration")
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
    print(f"{source}: {views.width}x{views.height}, {args.gaussians} Gaussians, appearance {args.appearance}, "
          f"torch ops on 1 thread, {args.busy} busy-loop process(es) beside")
    with busy_loops(args.busy):
        for threads in args.threads:
            cfg = gs_config(iterations=args.steps, init_points=args.gaussians, densify_from=0, densify_until=0,
                            appearance=args.appearance, sh_degree_interval=1, log_interval=args.steps // 2,
                            backend=args.backend, threads=threads)
            best, total = per_iteration(views, cfg, args.steps, args.repeats)
            print(f"  C kernels on {threads or torch.get_num_threads()} thread(s): {best * 1e3:.1f} ms per iteration "
                  f"(last run {total:.1f} s for {args.steps} steps incl. set-up)")
            print(f"  -> {args.iterations} iterations at this size: {best * args.iterations / 60:.1f} min")
            if args.no_breakdown:
                continue
            parts = min((breakdown(views, cfg, args.steps) for _ in range(args.repeats)), key=lambda p: sum(p.values()))
            print(f"  breakdown (ms per iteration, run with the smallest sum of {args.repeats}):")
            for name, v in parts.items():
                print(f"    {name:<16} {v * 1e3:6.2f}")
            print(f"    {'sum':<16} {sum(parts.values()) * 1e3:6.2f}")


if __name__ == "__main__":
    main()
