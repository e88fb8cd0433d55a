"""Geometric evaluation cost per model at the default config: depth rendering at the fusion views
(by the forward-only path the mesh stage takes, and for comparison through the model's own render),
TSDF fusion, and the surface distances (100k points each way).

    python benchmarks/recon.py [--gs results/coarse_gs/<key>] [--views 96] [--size 128]

Without ``--gs`` a Gaussian model is made of 20k small Gaussians on the target's surface (the size
of a default coarse model), so the benchmark needs no trained model.
"""

import argparse
import time
from pathlib import Path

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
import numpy as np
import torch

from splatrl.gs.infer import Renderer
from splatrl.gs.model import GaussianModel
from splatrl.recon import MeshConfig, MetricsConfig
from splatrl.recon.metrics import evaluate_surface, sample_surface
from splatrl.recon.tsdf import fuse_tsdf, gs_depth_maps, gt_depth_maps, mesh_views
from splatrl.target import TargetConfig, build_target


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gs", type=Path, default=None, help="a GS stage folder (model.pt); default: synthetic 20k")
    ap.add_argument("--views", type=int, default=MeshConfig.default().n_views)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    mcfg, qcfg = MeshConfig.default(), MetricsConfig.default()  # config/config.yaml's
    target = build_target(TargetConfig.default())
    D, r, dist = target.span, target.radius, 20.0
    if args.gs is not None:
        model = GaussianModel.load(args.gs / "model.pt")
    else:
        pts, _ = sample_surface(target.mesh, 20000, seed=0)
        model = GaussianModel.from_points(pts, np.full((len(pts), 3), 0.5), scales=np.full(len(pts), 0.008),
                                          opacity=0.9, sh_degree=0)  # fmt: skip
    vm, K, _ = mesh_views(args.views, dist, r, args.size, args.size)
    vox, trunc = mcfg.voxel_size * D, mcfg.truncation * D
    print(f"{model.num_gaussians} Gaussians, {args.views} views at {args.size}x{args.size}, voxel {1e3 * vox:.1f} mm, "
          f"{args.threads} thread(s)")  # fmt: skip
    gt_pts, gt_f = sample_surface(target.mesh, qcfg.n_points, 1)
    for mode in ("median", "expected"):
        def depths():
            return gs_depth_maps(model, vm, K, args.size, args.size, mode, mcfg.alpha_threshold, (dist - r, dist + r),
                                 mcfg.median_bins)  # fmt: skip

        (depth, _), t_render = _timed(depths)
        Renderer.fast_path = False  # the same views through GaussianModel.render / rasterize, as before
        (ref, _), t_ref = _timed(depths)
        Renderer.fast_path = True
        print(f"GS {mode:8s} depth through GaussianModel.render/rasterize: {t_ref:6.2f} s "
              f"({1e3 * t_ref / args.views:.0f} ms/view), forward-only path {t_render:.2f} s; identical: "
              f"{np.array_equal(depth, ref)}")  # fmt: skip
        mesh, t_fuse = _timed(lambda: fuse_tsdf(depth, vm, K, vox, trunc, dist + r + trunc, mcfg.min_views))
        (pred, _), t_sample = _timed(lambda: sample_surface(mesh, qcfg.n_points, 0))
        wing = target.label_names.index(qcfg.withheld_part)
        m, t_dist = _timed(lambda: evaluate_surface(pred, gt_pts, target.face_labels[gt_f], wing,
                                                    qcfg.fscore_threshold * D, D))  # fmt: skip
        print(f"GS {mode:8s} depth: render {t_render:6.2f} s ({1e3 * t_render / args.views:.0f} ms/view), "
              f"fuse {t_fuse:5.2f} s ({len(mesh.faces)} triangles), sample {t_sample:4.2f} s, "
              f"distances {t_dist:4.2f} s; Chamfer {m['chamfer']:.4f} D")  # fmt: skip
    depth, t_render = _timed(lambda: gt_depth_maps(target, vm, K, args.size, args.size))
    mesh, t_fuse = _timed(lambda: fuse_tsdf(depth, vm, K, vox, trunc, dist + r + trunc, mcfg.min_views))
    print(f"ground-truth floor: render {t_render:6.2f} s, fuse {t_fuse:5.2f} s ({len(mesh.faces)} triangles)")


if __name__ == "__main__":
    main()
