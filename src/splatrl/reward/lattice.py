"""The ground truth of the reward lattice, rendered once per dataset and lattice (stage
``lattice_gt``) and read by every PSNR grid and geometric error grid on it.

The lattice is the dataset's lit Sun contexts × ``psnr_grid.n_views`` Fibonacci view directions,
each camera at the dataset's range with its zoom framing (:func:`lattice_cameras`), at
``psnr_grid.width`` × ``height`` px (None: the dataset's image size, :func:`lattice_size`). Every
grid of every GS model on one dataset compares against the same ray-traced images, so they are
traced once and stored in :data:`LATTICE_FILE` (a compressed ``.npz``):

* ``view_dirs`` [V,3], ``contexts`` [S] (the lit contexts' indices), ``sun_dirs`` [S,3], ``size``
  (width, height): the lattice;
* ``mask`` [V,H,W]: the target's pixels (they do not depend on the Sun) and ``depth`` [V,H,W]
  float32: the ray tracer's camera-z depth, 0 off the target (the geometric grid's);
* ``lit`` [S,V,H,W]: the target's pixels in direct sunlight;
* ``rgb`` [P,3] float32 with ``rgb_offsets`` [S·V+1]: the image's values at the lit pixels of
  each (context, view) pair in turn, row-major. Every other pixel of a ground-truth image is
  exactly 0 (black background, no ambient light: :mod:`splatrl.render.raytrace`), so this holds
  the images whole at about a tenth of their size (the writer checks it).

:class:`LatticeGT` reads it back; :meth:`LatticeGT.render` returns what the ray tracer returned
for that pair, bit for bit, so a grid from the stored ground truth equals one traced afresh.
"""

from __future__ import annotations

import functools
import zipfile
from pathlib import Path
from typing import Sequence

import numpy as np

LATTICE_FILE = "lattice_gt.npz"
"""The stored ground truth in a ``lattice_gt`` stage folder."""
_KEYS = ("view_dirs", "contexts", "sun_dirs", "size", "mask", "depth", "lit", "rgb", "rgb_offsets")


def lattice_size(grid_cfg: dict, meta: dict) -> tuple[int, int]:
    """(width, height) [px] of the lattice's images: ``psnr_grid.width``/``height`` (a mapping
    with those keys), None meaning the dataset's (``meta.json``)."""
    return int(grid_cfg["width"] or meta["width"]), int(grid_cfg["height"] or meta["height"])


def lattice_cameras(meta: dict, n_views: int, width: int, height: int):
    """The lattice's views of dataset ``meta``: (view_dirs [V,3], camera), ``camera(view_dir) ->
    (viewmat [4,4], K [3,3])`` at the dataset's range and framing."""
    from splatrl.render.camera import fibonacci_sphere, look_at

    camera = functools.partial(look_at, distance=float(meta["camera_distance"]), radius=float(meta["target_radius"]),
                               width=int(width), height=int(height))  # fmt: skip
    return fibonacci_sphere(int(n_views)), camera


def lit_contexts(meta: dict) -> list[dict]:
    """The dataset's Sun contexts outside eclipse (the only ones a grid renders)."""
    return [c for c in meta["sun_contexts"] if not bool(c["eclipse"])]


def write_lattice_gt(path: Path, render, contexts: Sequence[dict], view_dirs: np.ndarray, camera, width: int,
                     height: int, depth: np.ndarray, progress: bool = False) -> dict:
    """Trace the lattice and write :data:`LATTICE_FILE` at ``path``.

    ``render(viewmat, K, width, height, sun_dir)`` is the ground-truth renderer (a dict with
    ``rgb``, ``mask`` and ``lit``, :meth:`splatrl.render.GroundTruthRenderer.render`);
    ``contexts`` the lit Sun contexts; ``depth`` [V,H,W] the ray tracer's depth at the views.
    Returns counts (pairs, lit pixels) for the stage's metrics. Raises ValueError when an image is
    not black off its lit pixels or the target's pixels change with the Sun."""
    from tqdm.auto import tqdm

    view_dirs = np.asarray(view_dirs, dtype=np.float64)
    cams = [camera(v) for v in view_dirs]
    V, S = len(view_dirs), len(contexts)
    mask = np.zeros((V, height, width), bool)
    lit = np.zeros((S, V, height, width), bool)
    values, counts = [], np.zeros(S * V, np.int64)
    bar = tqdm(total=S * V, desc="lattice_gt", disable=not progress, mininterval=1.0)
    for si, ctx in enumerate(contexts):
        sun = np.asarray(ctx["sun_dir"], dtype=np.float64)
        for vi, (viewmat, K) in enumerate(cams):
            o = render(viewmat, K, width, height, sun)
            rgb, m, li = np.asarray(o["rgb"], np.float32), np.asarray(o["mask"], bool), np.asarray(o["lit"], bool)
            if si == 0:
                mask[vi] = m
            elif not np.array_equal(mask[vi], m):
                raise ValueError(f"lattice_gt: the target's pixels in view {vi} change with the Sun (context {ctx['index']})")
            if np.any(rgb[~li] != 0):
                raise ValueError(f"lattice_gt: context {ctx['index']}, view {vi}: the image is not black off its lit pixels")
            lit[si, vi] = li
            values.append(rgb[li])
            counts[si * V + vi] = int(li.sum())
            bar.update()
    bar.close()
    offsets = np.concatenate([[0], np.cumsum(counts)])
    rgb_all = np.concatenate(values) if values else np.zeros((0, 3), np.float32)
    np.savez_compressed(
        Path(path), view_dirs=view_dirs, contexts=np.array([int(c["index"]) for c in contexts], np.int64),
        sun_dirs=np.array([np.asarray(c["sun_dir"], dtype=np.float64) for c in contexts]).reshape(S, 3),
        size=np.array([width, height], np.int64), mask=mask, depth=np.asarray(depth, np.float32), lit=lit,
        rgb=rgb_all.astype(np.float32), rgb_offsets=offsets,
    )  # fmt: skip
    return {"n_pairs": S * V, "n_views": V, "n_contexts": S, "lit_pixels": int(offsets[-1])}


class LatticeGT:
    """The stored ground truth of a lattice (:data:`LATTICE_FILE` in ``folder``, a ``lattice_gt``
    stage folder)."""

    def __init__(self, folder: Path):
        from splatrl.core.stagefiles import stage_file_error

        path = Path(folder) / LATTICE_FILE
        expected = "the ground truth of a reward lattice (stage lattice_gt)"
        try:
            with np.load(path, allow_pickle=False) as doc:
                data = {k: doc[k] for k in _KEYS}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:  # missing, truncated, a key missing
            raise stage_file_error(path, expected, e) from e
        self.path = path
        self.view_dirs, self.contexts, self.sun_dirs = data["view_dirs"], data["contexts"], data["sun_dirs"]
        self.width, self.height = (int(v) for v in data["size"])
        self.mask, self.depth, self.lit = data["mask"], data["depth"], data["lit"]
        self._rgb, self._offsets = data["rgb"], data["rgb_offsets"]
        V, S = len(self.view_dirs), len(self.contexts)
        shapes = {"mask": (V, self.height, self.width), "depth": (V, self.height, self.width),
                  "lit": (S, V, self.height, self.width), "rgb_offsets": (S * V + 1,)}  # fmt: skip
        bad = [k for k, shape in shapes.items() if data[k].shape != shape]
        if bad or self._rgb.shape != (int(self._offsets[-1]), 3):
            raise stage_file_error(path, expected, f"mis-shaped arrays {bad or ['rgb']}")
        self._row = {int(c): i for i, c in enumerate(self.contexts)}

    def check(self, contexts: Sequence[dict], view_dirs: np.ndarray, width: int, height: int) -> None:
        """ValueError unless the stored lattice is the one of these lit ``contexts``, ``view_dirs``
        and image size (a grid reads only the ground truth of its own lattice)."""
        view_dirs = np.asarray(view_dirs, dtype=np.float64)
        same = ((width, height) == (self.width, self.height) and view_dirs.shape == self.view_dirs.shape
                and np.array_equal(view_dirs, self.view_dirs)
                and [int(c["index"]) for c in contexts] == self.contexts.tolist()
                and np.array_equal(np.array([np.asarray(c["sun_dir"], np.float64) for c in contexts]).reshape(-1, 3),
                                   self.sun_dirs))  # fmt: skip
        if not same:
            raise ValueError(f"{self.path}: the stored ground truth is of another lattice ({len(self.view_dirs)} views, "
                             f"{self.width}x{self.height} px, contexts {self.contexts.tolist()}) than this grid's "
                             f"({len(view_dirs)} views, {width}x{height} px, contexts "
                             f"{[int(c['index']) for c in contexts]})")  # fmt: skip

    def render(self, context: int, view: int) -> dict:
        """The ground truth of lit context ``context`` (its index) at view ``view``: dict ``rgb``
        [H,W,3] float32, ``mask`` and ``lit`` [H,W] bool, as the ray tracer gave them."""
        k = self._row[int(context)] * len(self.view_dirs) + int(view)
        lit = self.lit[self._row[int(context)], view]
        rgb = np.zeros((self.height, self.width, 3), np.float32)
        rgb[lit] = self._rgb[self._offsets[k]:self._offsets[k + 1]]
        return {"rgb": rgb, "mask": self.mask[view], "lit": lit}
