"""Structure-from-motion timing: the captures' own points of one refined model (:mod:`splatrl.gs.sfm`).

    python benchmarks/sfm.py --dataset results/dataset/<key> --captures results/rollout/<key> [...] [--repeats 3]

Times :func:`splatrl.gs.sfm.capture_points` (COLMAP's SIFT on the captures and their nearest coarse
views, matching and verification of the selected pairs, the point triangulator at the known poses)
on a dataset's train split and one or more capture folders (a rollout or control folder, or a
refine's inputs), best of ``--repeats``, and prints seconds per stage of it, the pairs and the
points. The issue's bound: at most 60 s per model on 2 cores. Without arguments it takes the
newest ``results/dataset`` folder and the two newest ``results/rollout`` folders of this checkout.
"""

import argparse
import time
from pathlib import Path

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe)


def _newest(folder: Path, n: int) -> list[Path]:
    found = sorted((p for p in folder.glob("*") if (p / "transforms_train.json").exists()),
                   key=lambda p: p.stat().st_mtime, reverse=True)  # fmt: skip
    if len(found) < n:
        raise SystemExit(f"benchmarks/sfm.py: need {n} finished folder(s) under {folder}, found {len(found)}; "
                         "pass --dataset and --captures")  # fmt: skip
    return found[:n]


def main() -> None:
    from splatrl.config import default_config
    from splatrl.gs.sfm import ImageSet, SfMConfig, capture_points
    from splatrl.render.dataset import load_views

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, default=None)
    ap.add_argument("--captures", type=Path, nargs="+", default=None)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    dataset = a.dataset or _newest(Path("results/dataset"), 1)[0]
    captures = a.captures or _newest(Path("results/rollout"), 2)[:1]
    coarse = ImageSet.of_split(dataset, load_views(dataset, "train"))
    sets = [ImageSet.of_split(c, load_views(c, "train")) for c in captures]
    cfg = SfMConfig.from_dict(default_config()["refine"]["sfm"])
    best = None
    for _ in range(max(a.repeats, 1)):
        t0 = time.perf_counter()
        out = capture_points(coarse, sets, cfg)
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, out)
    wall, out = best
    r = out.report
    sec = r["seconds"]
    print(f"sfm: {r['n_capture_images']} captures ({len(sets)} set(s)) + {r['n_coarse_images']} coarse views, "
          f"{r['n_pairs']} pairs ({r['n_verified_pairs']} verified), {r['n_points']} points")  # fmt: skip
    print(f"  {wall:.2f} s per model (best of {a.repeats}): extract {sec['extract']:.2f} s, match "
          f"{sec['match']:.2f} s, triangulate {sec['triangulate']:.2f} s; bound 60 s")  # fmt: skip


if __name__ == "__main__":
    main()
