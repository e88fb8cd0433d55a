"""Reward-model timings: env-step queries, the default-config fit, the GS renders of the PSNR grid
and the grid itself.

    python benchmarks/reward.py [--part query|fit|render|grid|fisher|all] [--gaussians 18000] [--gs DIR]
                                [--size 128] [--views 200] [--threads 0] [--repeats 3] [--train 720]

* query: µs per call of ``SunSHRewardMap.reward`` / ``coefficients`` and ``real_sh_basis`` for one
  query (what the RL env does every step) and per sample for a batch of 1000 (best of 5 runs).
  Batch figures depend on BLAS threading: on a busy 2-core machine multi-threaded OpenBLAS
  spins on these small matrices (run with OPENBLAS_NUM_THREADS=1 for the single-thread figure).
* fit: wall seconds of fitting the Sun-conditioned MLP on 20 contexts × 200 views = 4000 samples
  × 5000 epochs (paper defaults), on a synthetic Sun-dependent field (the fit cost does not depend
  on the values).
* render: ms per forward-only 128² GS render (what a grid does per lattice point), back to back:
  ``GaussianModel.render`` one (view, Sun) pair per call, as the grids rendered before, against
  ``splatrl.gs.infer.Renderer`` (one call per view for all its lit Sun contexts), alternating,
  best of ``--repeats``, on ``--views`` (at most 40) of the lattice's views; and whether the pixels
  are the same. ``--threads`` sets the C kernels' threads (torch ops on one, as in the stages).
* grid: wall seconds of one PSNR grid at the default lattice (24 Sun contexts × 200 views,
  128×128) before (every pair's GS render by the model's render, every pair ray traced: what each
  of the five grids of a run did) and now (the ground truth traced once per dataset and stored,
  stage ``lattice_gt``; each grid reads it and renders through ``infer.Renderer``), the cost of
  tracing the ground truth once, and whether the two tables are identical. Eclipse contexts are
  not rendered and threads are set as in the stage (``splatrl.gs.raster.render_threads``).
  ``--views`` below 200 measures a subset and also prints the times scaled to 200 views (the cost
  is linear in the view count). The GS model is a crude one of ``--gaussians`` Gaussians on the
  target's surface, or a trained one (``--gs results/coarse_gs/<key>``).
* fisher: wall seconds of the information-gain grid (:mod:`splatrl.reward.fisher`, FisherRF's EIG)
  at the default lattice as ``compute_fisher_grid`` computes it: H_train over ``--train`` training
  views (full Fisher diagonals, measured on 8, scaled) and per lit pair ``ViewFisher.eig`` (the EIG
  without the [N, P] diagonal), against its target, today's PSNR grid's GS renders
  (``infer.Renderer``, one call per view) plus one ordinary backward per lattice pair (the model's
  render and a loss backward), all on ``--views`` views scaled to 200; also the full diagonal and
  ``eig()`` per pair (the grid's path before) and the largest relative difference of the two EIGs.
"""

import argparse
import time

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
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


def _grid_setup(n_gaussians: int, size: int, n_views: int, gs_dir):
    """The default lattice (24 Sun contexts at 400 km, eclipse ones not rendered, 200 Fibonacci
    views or a spread subset of ``n_views``) at ``size`` px around the default target, and a GS
    model: ``gs_dir``'s model.pt, else ``n_gaussians`` crude Gaussians on the target's surface."""
    import functools
    from pathlib import Path

    import trimesh

    from splatrl.config import default_config
    from splatrl.gs.model import GaussianModel
    from splatrl.orbit import in_eclipse, sun_direction_body
    from splatrl.render.camera import fibonacci_sphere, look_at
    from splatrl.target import TargetConfig, build_target

    cfg = default_config()
    target = build_target(TargetConfig.from_config(cfg))
    if gs_dir is not None:
        gs = GaussianModel.load(Path(gs_dir) / "model.pt")
    else:
        pts, faces = trimesh.sample.sample_surface(target.mesh, n_gaussians, seed=0)
        gs = GaussianModel.from_points(pts, np.asarray(target.albedo)[faces], normals=target.mesh.face_normals[faces])
    nu = 2 * np.pi * np.arange(24) / 24
    suns, ecl = sun_direction_body(nu, 0.0, 0.0), in_eclipse(nu, 400e3, 0.0, 0.0)
    contexts = [{"index": i, "true_anomaly": nu[i], "sun_dir": suns[i], "eclipse": bool(ecl[i])} for i in range(24)]
    camera = functools.partial(look_at, distance=float(cfg["dataset"]["camera_distance_m"]), radius=target.radius,
                               width=size, height=size)
    views = fibonacci_sphere(200)[:: max(1, 200 // n_views)][:n_views]  # spread subset of the 200
    source = f"model {gs_dir}" if gs_dir is not None else "crude model"
    return cfg, target, gs, contexts, camera, views, f"{source}, {gs.num_gaussians} Gaussians"


def bench_render(n_gaussians: int, size: int, n_views: int, gs_dir, threads: int, repeats: int) -> None:
    """ms per forward-only GS render: the model's own render (the training path, one (view, Sun)
    pair a call, as the grids rendered before) against splatrl.gs.infer.Renderer (one call per view
    for all its lit Sun contexts), alternating, best of ``repeats``; and that both give the same pixels."""
    import torch

    from splatrl.gs import native
    from splatrl.gs.infer import Renderer
    from splatrl.gs.raster import render_threads

    _, _, gs, contexts, camera, views, what = _grid_setup(n_gaussians, size, n_views, gs_dir)
    suns = np.array([c["sun_dir"] for c in contexts if not c["eclipse"]])
    cams = [camera(v) for v in views]
    pairs = len(cams) * len(suns)

    def old():
        with torch.no_grad():
            return [[gs.render(vm, K, size, size, s)["rgb"].numpy() for s in suns] for vm, K in cams]

    def new():
        r = Renderer(gs)  # its set-up (the activations) is part of the cost
        return [r.render_suns(r.camera(vm, K, size, size), suns)["rgb"].numpy() for vm, K in cams]

    best = {"old": np.inf, "new": np.inf}
    with render_threads(threads):
        same = all(np.array_equal(np.stack(a), b) for a, b in zip(old(), new()))  # also the warm-up
        for _ in range(repeats):
            for name, fn in (("old", old), ("new", new)):
                t0 = time.perf_counter()
                fn()
                best[name] = min(best[name], (time.perf_counter() - t0) / pairs)
        nth = native.threads()
    print(f"render {what}, {len(cams)} views x {len(suns)} lit contexts at {size}x{size}, C kernels on "
          f"{nth} thread(s), torch ops on 1: GaussianModel.render "
          f"{1e3 * best['old']:.2f} ms per render, infer.Renderer {1e3 * best['new']:.2f} ms per render "
          f"({best['old'] / best['new']:.1f}x, best of {repeats}); same pixels: {same}")


def bench_grid(n_gaussians: int, size: int, n_views: int, gs_dir) -> None:
    """The PSNR grid as each of the five grids made it before (every pair's GS render by the
    model's render, every pair ray traced) against now (the lattice's ground truth traced once and
    stored, each grid reading it and rendering view by view through infer.Renderer); then the
    geometric error grid that the psnr_grid stage also makes on the same lattice."""
    import tempfile
    from pathlib import Path

    from splatrl.gs.raster import render_threads
    from splatrl.recon.tsdf import gt_depth_maps
    from splatrl.render import GroundTruthRenderer
    from splatrl.reward.config import PSNRGridConfig
    from splatrl.reward.lattice import LATTICE_FILE, LatticeGT, write_lattice_gt
    from splatrl.reward.psnr import compute_psnr_grid
    from splatrl.reward.config import GeoGridConfig
    from splatrl.reward.geo import GeoGrid
    from splatrl.stages.psnr_grid import gs_render_fn, gs_render_suns_fn, wrong_maps

    cfg, target, gs, contexts, camera, views, what = _grid_setup(n_gaussians, size, n_views, gs_dir)
    gt = GroundTruthRenderer(target, **cfg["render"])
    g = PSNRGridConfig.from_config(cfg)
    lit = [c for c in contexts if not c["eclipse"]]
    scale = 200 / len(views)
    at200 = (lambda s: f" ({s * scale:.0f} s at 200 views)") if len(views) < 200 else (lambda s: "")

    def render_gt(viewmat, K, w, h, sun_dir):
        o = gt.render(viewmat, K, w, h, sun_dir)
        return {"rgb": o["rgb"], "mask": o["mask"], "lit": o["lit"]}

    with render_threads(), tempfile.TemporaryDirectory() as tmp:  # as the stages render
        t0 = time.perf_counter()
        table_old, t_old = compute_psnr_grid(gs_render_fn(gs), render_gt, camera, contexts, views, size, size,
                                             g.psnr_low_db, g.psnr_high_db, measure=g.measure)
        old_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        cams = [camera(v) for v in views]
        depth = gt_depth_maps(target, np.stack([c[0] for c in cams]), np.stack([c[1] for c in cams]), size, size)
        write_lattice_gt(Path(tmp) / LATTICE_FILE, gt.render, lit, views, camera, size, size, depth)
        once_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        lattice = LatticeGT(Path(tmp))
        read_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        table_new, t_new = compute_psnr_grid(None, None, camera, contexts, views, size, size, g.psnr_low_db,
                                             g.psnr_high_db, measure=g.measure, render_pred_suns=gs_render_suns_fn(gs),
                                             ground_truth=lambda c, vi: lattice.render(c["index"], vi))  # fmt: skip
        new_s = time.perf_counter() - t0 + read_s
        geo_cfg = GeoGridConfig.from_config(cfg)
        t0 = time.perf_counter()  # the geometric error grid on the same lattice (the same ground truth)
        d = float(cfg["dataset"]["camera_distance_m"])
        wrong = wrong_maps(gs, cams, size, size, lattice.depth,
                           (d - target.radius, d + target.radius), float(target.span), geo_cfg)  # fmt: skip
        geo_depth_s = time.perf_counter() - t0
        geo = GeoGrid(wrong, views, geo_cfg.error_low, geo_cfg.error_high)
        for c in contexts:
            for vi in range(len(views)):
                geo.add_eclipse(c, vi) if c["eclipse"] else geo.add(c, vi, lattice.render(c["index"], vi))
        geo_s = time.perf_counter() - t0
    n = t_old["n_rendered"]
    same = table_old.to_csv(index=False, float_format="%.9g") == table_new.to_csv(index=False, float_format="%.9g")
    print(f"grid   {what}, 24 contexts x {len(views)} views at {size}x{size} ({n} rendered pairs); "
          f"mean PSNR {table_new['psnr'].mean():.1f} dB; identical tables: {same}")
    print(f"  before: {old_s:.1f} s per grid{at200(old_s)}: GS {1e3 * t_old['render_pred_s'] / n:.2f} ms/render, "
          f"ground truth ray traced {1e3 * t_old['render_gt_s'] / n:.2f} ms/image ({t_old['render_gt_s']:.1f} s)")
    print(f"  now:    ground truth once per dataset {once_s:.1f} s{at200(once_s)} (traced and stored); per grid "
          f"{new_s:.1f} s{at200(new_s)}: GS {1e3 * t_new['render_pred_s'] / n:.2f} ms/render, ground truth read "
          f"{read_s:.2f} s + {1e3 * t_new['render_gt_s'] / n:.2f} ms/image ({t_new['render_gt_s']:.1f} s)")
    print(f"  geometric error grid on the same lattice: {geo_s:.1f} s{at200(geo_s)} ({geo_depth_s:.1f} s of it the "
          f"{len(views)} median-depth renders), mean error {geo.table()['error'].mean():.3f}")


def bench_fisher(n_gaussians: int, size: int, n_views: int, gs_dir, n_train: int) -> None:
    """The information-gain grid's cost per grid, as compute_fisher_grid computes it (H_train from
    full Fisher diagonals; per lit pair ViewFisher.eig, no diagonal), against today's PSNR grid
    renders + one backward per pair; and the full diagonal's EIG per pair (the grid's path before)
    with the largest relative difference of the two."""
    import torch

    from splatrl.gs import raster
    from splatrl.gs.infer import Renderer
    from splatrl.reward.fisher import ViewFisher, eig

    _, _, gs, contexts, camera, views, what = _grid_setup(n_gaussians, size, n_views, gs_dir)
    lit = [c for c in contexts if not c["eclipse"]]
    suns = np.array([c["sun_dir"] for c in lit])
    cams = [camera(v) for v in views]
    with raster.render_threads():
        vf = ViewFisher(gs)
        t0 = time.perf_counter()
        H_train = torch.zeros(vf.N, vf.P)
        for i in range(8):  # training views: one camera and one Sun each
            cam = vf.camera(*camera(views[i % len(views)]), size, size)
            H_train += vf.diagonal(cam, suns[(5 * i) % len(suns)])
        train_view_s = (time.perf_counter() - t0) / 8
        t0 = time.perf_counter()
        W = vf.eig_weights(H_train, 1e-6)
        fast = []
        for viewmat, K in cams:
            cam = vf.weighted_camera(vf.camera(viewmat, K, size, size), W)
            fast += [vf.eig(cam, s) for s in suns]
        fisher_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        full = []
        for viewmat, K in cams:
            cam = vf.camera(viewmat, K, size, size)
            full += [eig(vf.diagonal(cam, s), H_train, 1e-6) for s in suns]
        full_s = time.perf_counter() - t0
        renderer = Renderer(gs)
        t0 = time.perf_counter()
        for viewmat, K in cams:
            renderer.render_suns(renderer.camera(viewmat, K, size, size), suns)
        psnr_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        for viewmat, K in cams:
            for s in suns:
                gs.zero_grad(set_to_none=True)
                gs.render(viewmat, K, size, size, s, depth=False)["rgb"].sum().backward()
        backward_s = time.perf_counter() - t0
    n = len(cams) * len(suns)
    scale = 200 / len(cams)
    h_train_s = train_view_s * n_train
    rel = float(np.max(np.abs(np.asarray(fast) / np.asarray(full) - 1.0)))
    print(f"fisher {what}, {len(lit)} lit contexts x {len(cams)} views at {size}x{size} ({n} pairs; per grid: x{scale:.0f} "
          f"to 200 views)")  # fmt: skip
    print(f"  EIG grid: {fisher_s * scale:.1f} s per grid ({1e3 * fisher_s / n:.2f} ms per pair: projection Jacobian, "
          f"compositing forward and weights per view; colour terms, Fisher backward, EIG sums per pair) + H_train {h_train_s:.1f} s "
          f"({n_train} training views at {1e3 * train_view_s:.1f} ms, full diagonals) = "
          f"{fisher_s * scale + h_train_s:.1f} s")  # fmt: skip
    print(f"  full diagonal per pair, then eig(): {full_s * scale:.1f} s per grid ({1e3 * full_s / n:.2f} ms per "
          f"pair); largest relative EIG difference {rel:.1e}")  # fmt: skip
    print(f"  target: PSNR grid's GS renders {psnr_s * scale:.1f} s + one backward per pair {backward_s * scale:.1f} s "
          f"({1e3 * backward_s / n:.1f} ms) = {(psnr_s + backward_s) * scale:.1f} s per grid")  # fmt: skip


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=["query", "fit", "render", "grid", "fisher", "all"], default="all")
    ap.add_argument("--gaussians", type=int, default=18000, help="Gaussians in the crude GS model (render, grid)")
    ap.add_argument("--gs", default=None, help="a GS stage folder (model.pt) instead of the crude model (render, grid)")
    ap.add_argument("--views", type=int, default=200, help="view directions to measure (render, grid), <= 200")
    ap.add_argument("--size", type=int, default=128, help="image side [px] (render, grid)")
    ap.add_argument("--threads", type=int, default=0, help="C kernel threads of the render part (0: torch's count)")
    ap.add_argument("--repeats", type=int, default=3, help="alternating repeats of the render part (best of)")
    ap.add_argument("--train", type=int, default=720, help="training views of H_train (fisher; default: the dataset's)")
    args = ap.parse_args()
    views = min(max(args.views, 1), 200)
    if args.part in ("query", "all"):
        bench_query()
    if args.part in ("fit", "all"):
        bench_fit()
    if args.part in ("render", "all"):
        bench_render(args.gaussians, args.size, min(views, 40), args.gs, args.threads, args.repeats)
    if args.part in ("grid", "all"):
        bench_grid(args.gaussians, args.size, views, args.gs)
    if args.part in ("fisher", "all"):
        bench_fisher(args.gaussians, args.size, min(views, 40), args.gs, args.train)


if __name__ == "__main__":
    main()
