"""GPU check (needs a CUDA GPU and gsplat): the gsplat backend against the C backend, and the
iteration speed of paper-scale ``coarse_gs`` training on CUDA.

1. ``compare``: one scene (random Gaussians filling a ~1 m sphere, opacities in (0.1, 0.9), seen
   by a camera framed on it at --size px) rendered with ``backend="gsplat"`` on CUDA and with the C
   backend (``"cpu"``) on the CPU, same parameters. Prints the max |difference| of rgb, alpha and
   depth (and the fraction of pixels off by more than 1e-3), then the gradient of one fixed random
   linear loss of rgb and depth w.r.t. each parameter (means, quats, scales, opacities, colors):
   max |difference| and the relative difference ‖g_gsplat - g_cpu‖ / ‖g_cpu‖.
2. ``train``: :func:`splatrl.gs.train.train` with the ``gs`` section of config/config.yaml overlaid
   by config/paper.yaml (the pipeline's paper run) for --iterations iterations on synthetic teacher
   views at --size px, once with ``backend="gsplat"`` on CUDA; prints ms per iteration over the
   second half of the run (from the curve's elapsed time), the Gaussian count at the end and the
   30,000-iteration time that rate projects (a lower bound while densification still grows the
   model). With --cpu-iterations > 0 the same config runs that many iterations with the C backend
   on the CPU for comparison.

    .venv/bin/python benchmarks/gpu_check.py [--part compare|train|all] [--size 256] [--gaussians 20000]
                                             [--iterations 1000] [--cpu-iterations 0]

Exits with status 2 when CUDA or gsplat is missing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
import numpy as np
import torch
import yaml

from splatrl.gs import raster

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ("means", "quats", "scales", "opacities", "colors")


def scene(n: int, size: int, seed: int = 0):
    """Parameters (dict of CPU tensors: means [n,3], quats [n,4], scales [n,3], opacities [n],
    colors [n,3]) and the camera (viewmat [4,4], K [3,3]) of a ~1 m cloud seen from 6 m."""
    from splatrl.render.camera import look_at

    g = torch.Generator().manual_seed(seed)
    params = {
        "means": torch.randn(n, 3, generator=g) * 0.35,
        "quats": torch.randn(n, 4, generator=g),
        "scales": 0.004 + 0.03 * torch.rand(n, 3, generator=g),
        "opacities": 0.1 + 0.8 * torch.rand(n, generator=g),
        "colors": torch.rand(n, 3, generator=g),
    }
    vm, K = look_at(np.array([0.3, -0.4, 0.87]) / np.linalg.norm([0.3, -0.4, 0.87]), 6.0, 1.0, size, size)
    return params, torch.as_tensor(vm, dtype=torch.float32), torch.as_tensor(K, dtype=torch.float32)


def render_and_grads(params, vm, K, size: int, backend: str, device: str, weights):
    """Render with ``backend`` on ``device``; returns (rgb, alpha, depth as CPU tensors, dict of
    CPU gradients of Σ weights_rgb·rgb + Σ weights_depth·depth per parameter)."""
    leaves = {k: v.to(device).clone().requires_grad_(True) for k, v in params.items()}
    out = raster.rasterize(leaves["means"], leaves["quats"], leaves["scales"], leaves["opacities"], leaves["colors"],
                           vm.to(device), K.to(device), size, size, background=torch.zeros(3, device=device),
                           backend=backend)
    w_rgb, w_depth = (w.to(device) for w in weights)
    ((out["rgb"] * w_rgb).sum() + (out["depth"] * w_depth).sum()).backward()
    images = tuple(out[k].detach().cpu() for k in ("rgb", "alpha", "depth"))
    return images, {k: v.grad.detach().cpu() for k, v in leaves.items()}


def compare(n: int, size: int) -> None:
    params, vm, K = scene(n, size)
    g = torch.Generator().manual_seed(1)
    weights = (torch.rand(size, size, 3, generator=g), 0.1 * torch.rand(size, size, 1, generator=g))
    imgs_g, grads_g = render_and_grads(params, vm, K, size, "gsplat", "cuda", weights)
    with raster.render_threads():
        imgs_c, grads_c = render_and_grads(params, vm, K, size, "cpu", "cpu", weights)
    print(f"compare: {n} Gaussians, {size}x{size} px, gsplat (CUDA) vs cpu (C library)")
    print(f"  covered pixels (alpha > 0.01): {float((imgs_c[1] > 0.01).float().mean()):.3f}")
    for name, a, b in zip(("rgb", "alpha", "depth"), imgs_g, imgs_c):
        d = (a - b).abs()
        print(f"  {name:6s} max |diff| {float(d.max()):.3e}   fraction > 1e-3: {float((d > 1e-3).float().mean()):.4f}")
    for k in PARAMS:
        d = grads_g[k] - grads_c[k]
        rel = float(d.norm() / grads_c[k].norm().clamp_min(1e-30))
        print(f"  grad {k:9s} max |diff| {float(d.abs().max()):.3e}   max |grad| {float(grads_c[k].abs().max()):.3e}"
              f"   relative {rel:.3e}")


def paper_gs_config(**overrides) -> dict:
    """The ``gs`` section of config/config.yaml overlaid by config/paper.yaml, plus ``overrides``."""
    cfg = {}
    for name in ("config.yaml", "paper.yaml"):
        doc = yaml.safe_load((ROOT / "config" / name).read_text()) or {}
        cfg.update(doc.get("gs") or {})
    cfg.update(overrides)
    return cfg


def time_training(views, iterations: int, backend: str) -> None:
    from splatrl.gs.config import GSConfig
    from splatrl.gs.raster import resolve_device
    from splatrl.gs.train import train

    overrides = {"iterations": iterations, "backend": backend, "log_interval": max(iterations // 10, 1),
                 "eval_interval": 0}
    if "checkpoint_interval" in GSConfig.__dataclass_fields__:
        overrides["checkpoint_interval"] = 0  # time the training alone
    cfg = GSConfig.from_dict(paper_gs_config(**overrides))
    device = resolve_device(backend, strict=True, setting="gs.backend")  # as train() resolves it
    _, curve = train(views, cfg, seed=0, progress=False)
    half = curve[curve["iteration"] >= iterations // 2]
    if len(half) >= 2:
        dt = (half["elapsed_s"].iloc[-1] - half["elapsed_s"].iloc[0]) / (half["iteration"].iloc[-1] - half["iteration"].iloc[0])
    else:
        dt = curve["elapsed_s"].iloc[-1] / iterations
    print(f"train [{backend} on {device}]: {iterations} iterations at {views.width}x{views.height} px, "
          f"{1e3 * dt:.2f} ms/iteration (second half), {int(curve['n_gaussians'].iloc[-1])} Gaussians at the end, "
          f"psnr_train {curve['psnr_train'].iloc[-1]:.2f} dB; 30000 iterations at this rate: {30000 * dt / 60:.1f} min")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", default="all", choices=["compare", "train", "all"])
    ap.add_argument("--size", type=int, default=256, help="image size [px] (paper.yaml: 256)")
    ap.add_argument("--gaussians", type=int, default=20000, help="Gaussians of the compare scene")
    ap.add_argument("--iterations", type=int, default=1000, help="training iterations on CUDA")
    ap.add_argument("--cpu-iterations", type=int, default=0, help="training iterations with the C backend (0: skip)")
    args = ap.parse_args()
    if not torch.cuda.is_available() or not raster.gsplat_available():
        print(f"gpu_check needs CUDA and gsplat: cuda={torch.cuda.is_available()}, gsplat={raster.gsplat_available()}")
        return 2
    import gsplat

    print(f"device: {torch.cuda.get_device_name(0)}; torch {torch.__version__} (CUDA {torch.version.cuda}); "
          f"gsplat {getattr(gsplat, '__version__', '?')}")
    if args.part in ("compare", "all"):
        compare(args.gaussians, args.size)
    if args.part in ("train", "all"):
        sys.path.insert(0, str(ROOT / "tests"))
        from synthetic_gs import teacher_views  # the test fixture

        views = teacher_views(n_views=64, size=args.size, n_gaussians=5000, seed=0)
        time_training(views, args.iterations, "gsplat")
        if args.cpu_iterations > 0:
            time_training(views, args.cpu_iterations, "cpu")
    return 0


if __name__ == "__main__":
    sys.exit(main())
