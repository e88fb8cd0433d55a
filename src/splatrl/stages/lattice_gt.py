"""Stage ``lattice_gt``: the ground truth of the reward lattice (the dataset's lit Sun contexts ×
``psnr_grid.n_views`` full-sphere views), ray traced once per dataset and lattice for every PSNR
grid and geometric error grid on it (:mod:`splatrl.reward.lattice`): images, target pixels, lit
pixels and the ray tracer's depth."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from splatrl.core.io import write_json, write_timings
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.recon.tsdf import gt_depth_maps
from splatrl.render import GroundTruthRenderer
from splatrl.render.dataset import read_meta
from splatrl.reward.lattice import LATTICE_FILE, lattice_cameras, lattice_size, lit_contexts, write_lattice_gt
from splatrl.target import load_target


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``lattice_gt``. Reads ``cfg["psnr_grid"]``'s ``n_views``, ``width`` and ``height``
    (the lattice) and ``cfg["render"]`` (the ray tracer's shading); ``inputs``: ``target``,
    ``dataset`` (Sun contexts, camera range, framing radius, image size). Writes
    :data:`~splatrl.reward.lattice.LATTICE_FILE`, ``metrics.json`` and ``timings.json``."""
    t_start = time.perf_counter()
    lattice = cfg["psnr_grid"]
    meta = read_meta(inputs["dataset"])
    width, height = lattice_size(lattice, meta)
    target = load_target(inputs["target"])
    gt = GroundTruthRenderer(target, **(cfg["render"]))
    views, camera = lattice_cameras(meta, int(lattice["n_views"]), width, height)
    cams = [camera(v) for v in views]
    t0 = time.perf_counter()
    # the geometric grid's depth, from the mesh stage's ground-truth depth renderer as it always was
    depth = gt_depth_maps(target, np.stack([c[0] for c in cams]), np.stack([c[1] for c in cams]), width, height)
    depth_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    counts = write_lattice_gt(Path(out) / LATTICE_FILE, gt.render, lit_contexts(meta), views, camera, width, height,
                              depth, progress=True)  # fmt: skip
    render_s = time.perf_counter() - t0
    write_json(Path(out) / METRICS_FILE, {**counts, "width": width, "height": height,
                                          "target_pixels": int((depth > 0).sum())})  # fmt: skip
    write_timings(out, {"total_s": time.perf_counter() - t_start, "depth_s": depth_s, "render_and_write_s": render_s,
                        "ms_per_gt_render": 1e3 * render_s / max(1, counts["n_pairs"])})  # fmt: skip
