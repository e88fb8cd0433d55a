"""Reward-model timings: env-step queries, the default-config fit, and the default-config PSNR grid.

    python benchmarks/reward.py [--part query|fit|grid|all] [--gaussians 5000] [--size 128] [--views 200]

* query: µs per call of ``SunSHRewardMap.reward`` / ``coefficients`` and ``real_sh_basis`` for one
  query (what the RL env does every step) and per sample for a batch of 1000 (best of 5 runs).
  Batch figures depend on BLAS threading: on a busy 2-core machine multi-threaded OpenBLAS
  spins on these small matrices (run with OPENBLAS_NUM_THREADS=1 for the single-thread figure).
* fit: wall seconds of fitting the Sun-conditioned MLP on 20 contexts × 200 views = 4000 samples
  × 5000 epochs (paper defaults), on a synthetic Sun-dependent field (the fit cost does not depend
  on the values).
* grid: wall seconds of the PSNR grid at the default config (24 Sun contexts × 200 views,
  128×128), a crude GS model of ``--gaussians`` Gaussians on the target's surface against the ray
  tracer; eclipse contexts are not rendered and threads are set as in the stage
  (``splatrl.gs.raster.render_threads``). ``--views`` below 200 measures a subset and also prints the time
  scaled to 200 views (the cost is linear in the view count).
"""

import argparse
import time

import numpy as np


def _best(fn, repeat: int = 5, number: int = 200) -> float:
    """Best mean seconds per call of ``fn`` over ``repeat`` runs of ``number`` calls."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def bench_query() -> None:
    import torch

    from splatrl.reward.model import SunSHRewardMap, build_coefficient_mlp, eclipse_sun_x
    from splatrl.core.sh import real_sh_basis

    torch.manual_seed(0)
    model = SunSHRewardMap.from_torch(build_coefficient_mlp(4, 64, 3), 4, eclipse_gate=eclipse_sun_x(400e3))
    rng = np.random.default_rng(0)
    s1, v1 = np.array([[0.6, -0.8, 0.0]]), np.array([[0.2, 0.3, 0.93]])
    sb, vb = rng.normal(size=(1000, 3)), rng.normal(size=(1000, 3))
    rows = [
        ("real_sh_basis(v [1,3], 4)", lambda: real_sh_basis(v1, 4), 1),
        ("coefficients(s [1,3])", lambda: model.coefficients(s1), 1),
        ("reward(s [1,3], v [1,3])", lambda: model.reward(s1, v1), 1),
        ("real_sh_basis(v [1000,3], 4)", lambda: real_sh_basis(vb, 4), 1000),
        ("coefficients(s [1000,3])", lambda: model.coefficients(sb), 1000),
        ("reward(s [1000,3], v [1000,3])", lambda: model.reward(sb, vb), 1000),
    ]
    for name, fn, n in rows:
        t = _best(fn, number=200 if n == 1 else 20)
        print(f"query  {name:34s} {1e6 * t:9.1f} µs/call  ({1e6 * t / n:.2f} µs/sample)")


def bench_fit() -> None:
    from splatrl.orbit import sun_direction_body
    from splatrl.render.camera import fibonacci_sphere
    from splatrl.reward.config import RewardModelConfig
    from splatrl.reward.model import fit_sun_sh_reward_map

    nu = 2 * np.pi * np.arange(24) / 24
    keep = ~np.isin(np.arange(24), [0, 6, 12, 18])
    suns, views = sun_direction_body(nu[keep], 0.0, 0.0), fibonacci_sphere(200)
    s, v = np.repeat(suns, 200, 0), np.tile(views, (len(suns), 1))
    r = np.clip(0.5 - 0.4 * np.sum(s * v, -1) + 0.3 * v[:, 2] ** 2, 0, 1)
    cfg = RewardModelConfig.default()  # config/config.yaml's
    t0 = time.perf_counter()
    _, info = fit_sun_sh_reward_map(s, v, r, cfg, seed=0)
    total = time.perf_counter() - t0
    print(
        f"fit    {len(r)} samples x {cfg.epochs} epochs (MLP 3-{cfg.hidden}x{cfg.layers}-25): "
        f"{info['fit_s']:.2f} s loop, {total:.2f} s with setup ({1e3 * info['fit_s'] / cfg.epochs:.2f} ms/epoch)"
    )


def bench_grid(n_gaussians: int, size: int, n_views: int) -> None:
    import functools

    import trimesh

    from splatrl.config import default_config
    from splatrl.gs.model import GaussianModel
    from splatrl.orbit import in_eclipse, sun_direction_body
    from splatrl.render import GroundTruthRenderer
    from splatrl.render.camera import fibonacci_sphere, look_at
    from splatrl.reward.psnr import compute_psnr_grid
    from splatrl.gs.raster import render_threads
    from splatrl.stages.psnr_grid import gs_render_fn
    from splatrl.reward.config import PSNRGridConfig
    from splatrl.target import TargetConfig, build_target

    cfg = default_config()
    target = build_target(TargetConfig.from_config(cfg))
    pts, faces = trimesh.sample.sample_surface(target.mesh, n_gaussians, seed=0)
    gs = GaussianModel.from_points(pts, np.asarray(target.albedo)[faces], normals=target.mesh.face_normals[faces])
    gt = GroundTruthRenderer(target, **cfg["render"])
    nu = 2 * np.pi * np.arange(24) / 24
    suns, ecl = sun_direction_body(nu, 0.0, 0.0), in_eclipse(nu, 400e3, 0.0, 0.0)
    contexts = [{"index": i, "true_anomaly": nu[i], "sun_dir": suns[i], "eclipse": bool(ecl[i])} for i in range(24)]
    camera = functools.partial(look_at, distance=20.0, radius=target.radius, width=size, height=size)

    def render_gt(viewmat, K, w, h, sun_dir):
        return gt.render(viewmat, K, w, h, sun_dir)["rgb"]

    views = fibonacci_sphere(200)[:: max(1, 200 // n_views)][:n_views]  # spread subset of the 200
    t0 = time.perf_counter()
    with render_threads():  # as run_psnr_grid renders
        g = PSNRGridConfig.from_config(cfg)
        table, timing = compute_psnr_grid(gs_render_fn(gs), render_gt, camera, contexts, views, size, size,
                                          g.psnr_low_db, g.psnr_high_db, measure=g.measure)
    total = time.perf_counter() - t0
    n = timing["n_rendered"]
    scaled = f" (x{200 / len(views):.1f}: {total * 200 / len(views):.0f} s at 200 views)" if len(views) < 200 else ""
    print(
        f"grid   24 contexts x {len(views)} views at {size}x{size}, {n_gaussians} Gaussians: {total:.1f} s total{scaled}, "
        f"{n} rendered pairs, GS {1e3 * timing['render_pred_s'] / n:.2f} ms/image, "
        f"GT {1e3 * timing['render_gt_s'] / n:.2f} ms/image; mean PSNR {table['psnr'].mean():.1f} dB"
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=["query", "fit", "grid", "all"], default="all")
    ap.add_argument("--gaussians", type=int, default=5000, help="Gaussians in the crude GS model (grid part)")
    ap.add_argument("--views", type=int, default=200, help="view directions to measure (grid part), <= 200")
    ap.add_argument("--size", type=int, default=128, help="image side [px] (grid part)")
    args = ap.parse_args()
    if args.part in ("query", "all"):
        bench_query()
    if args.part in ("fit", "all"):
        bench_fit()
    if args.part in ("grid", "all"):
        bench_grid(args.gaussians, args.size, min(max(args.views, 1), 200))


if __name__ == "__main__":
    main()
