"""Capture sets without a policy and without dynamics (the ``control`` stage's algorithms).

* ``random`` (``random-31``, a control): view directions uniform over the full sphere and true
  anomalies uniform over the lit part of the orbit (seeded), kept only when at least
  ``novelty_deg`` from every earlier one, as a policy's successful captures are
  (:func:`random_views`).
* ``oracle`` (``oracle-31``, an upper reference): the (Sun context, view direction) pairs of the
  coarse model's measured PSNR grid with the highest reward (eq. 10), taken greedily, each view at
  least ``novelty_deg`` from the views already taken (:func:`oracle_views`).
* ``fisher_greedy`` (``fisher-greedy-31``, an upper reference): FisherRF's greedy selection on the
  coarse model's information-gain grid: the lit pair of largest EIG among those novel to the views
  taken, its Fisher information added to H, repeated (:class:`FisherGreedy`,
  :func:`splatrl.reward.fisher.fisher_greedy_views`).

:func:`control_captures` gives either as capture requests for
:func:`splatrl.rl.captures.write_capture_set`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from splatrl.core.stagefiles import stage_file_error
from splatrl.core.variants import CONTROL_RULES
from splatrl.orbit.config import OrbitConfig
from splatrl.orbit.sun import in_eclipse, sun_direction_body
from splatrl.reward.psnr import GRID_FILE

LABELS = {  # the "label" of a control folder's metrics.json
    "random": "control: random views, no dynamics, no policy",
    "oracle": "upper reference: greedy by the coarse model's measured PSNR-grid reward, no dynamics, no policy",
    "fisher_greedy": "upper reference: FisherRF's greedy information gain on the coarse model's Fisher grid, "
                     "no dynamics, no policy",
}
ORACLE_COLUMNS = ("context", "true_anomaly", "eclipse", "sun_x", "sun_y", "sun_z", "view", "view_x", "view_y",
                  "view_z", "psnr", "reward")  # fmt: skip
"""Columns of the PSNR grid the oracle reads (:data:`splatrl.reward.psnr.GRID_COLUMNS` holds them)."""


def random_views(n: int, novelty_deg: float, orbit: OrbitConfig, seed: int, max_draws: int = 100_000) -> pd.DataFrame:
    """``n`` mutually novel uniform view directions with uniform lit true anomalies: columns
    true_anomaly [rad], view_x..z, sun_x..z (body frame)."""
    rng = np.random.default_rng([int(seed), 31])
    cos_novel = math.cos(math.radians(novelty_deg))
    views, nus = [], []
    for _ in range(max_draws):
        if len(views) == n:
            break
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        nu = rng.uniform(0.0, 2 * math.pi)
        if in_eclipse(nu, orbit.altitude_m, orbit.sun_longitude, orbit.sun_elevation):
            continue
        if views and float(np.max(np.asarray(views) @ v)) > cos_novel:
            continue
        views.append(v)
        nus.append(nu)
    if len(views) < n:
        raise RuntimeError(f"control: found only {len(views)} of {n} mutually novel views ({novelty_deg} deg) in {max_draws} draws")
    views, nus = np.asarray(views), np.asarray(nus)
    suns = sun_direction_body(nus, orbit.sun_longitude, orbit.sun_elevation)
    return pd.DataFrame({"true_anomaly": nus, "view_x": views[:, 0], "view_y": views[:, 1], "view_z": views[:, 2],
                         "sun_x": suns[:, 0], "sun_y": suns[:, 1], "sun_z": suns[:, 2]})  # fmt: skip


def read_grid_for_oracle(folder: Path) -> pd.DataFrame:
    """The ``psnr_grid.csv`` of a ``psnr_grid`` stage folder, checked for :data:`ORACLE_COLUMNS`
    and a finite reward in every lit row; StageFileError naming the file and what is wrong."""
    path = Path(folder) / GRID_FILE
    expected = f"a PSNR-grid table (CSV with columns {', '.join(ORACLE_COLUMNS)})"
    try:
        grid = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError) as e:
        raise stage_file_error(path, expected, e) from e
    missing = [c for c in ORACLE_COLUMNS if c not in grid.columns]
    if missing:
        raise stage_file_error(path, expected, f"missing column(s) {missing}")
    grid["eclipse"] = grid["eclipse"].astype(bool)
    bad = ~grid["eclipse"] & ~np.isfinite(grid["reward"].to_numpy(float))
    if bad.any():
        raise stage_file_error(path, expected + " with a finite reward in every lit row", f"{int(bad.sum())} lit row(s) without")
    return grid


def oracle_views(grid: pd.DataFrame, n: int, novelty_deg: float) -> pd.DataFrame:
    """The greedy oracle: ``n`` lit (context, view) rows of a PSNR grid, by reward, mutually novel.

    Repeatedly takes the lit row with the highest ``reward`` whose view direction is at least
    ``novelty_deg`` from every view already taken. Ties (eq. 10 saturates at 1 below 20 dB) go to
    the lower ``psnr`` [dB] (the larger error), then the lower context and view index.
    ``grid``: rows per (Sun context, view direction) with :data:`ORACLE_COLUMNS`. Returns columns
    true_anomaly [rad], view_x..z, sun_x..z (body frame), context, view, reward_seen (the grid's
    reward of the pair), in the order taken; RuntimeError if fewer than ``n`` qualify.
    """
    lit = grid[~grid["eclipse"].astype(bool)]
    order = lit.sort_values(["reward", "psnr", "context", "view"], ascending=[False, True, True, True], kind="mergesort",
                            na_position="last")  # fmt: skip
    views = order[["view_x", "view_y", "view_z"]].to_numpy(float)
    views = views / np.linalg.norm(views, axis=1, keepdims=True)
    cos_novel = math.cos(math.radians(novelty_deg))
    taken: list[int] = []
    for i, v in enumerate(views):
        if len(taken) == n:
            break
        if taken and float(np.max(views[taken] @ v)) > cos_novel:
            continue
        taken.append(i)
    if len(taken) < n:
        raise RuntimeError(f"control (oracle): the PSNR grid has only {len(taken)} of {n} mutually novel lit views "
                           f"({novelty_deg} deg; {lit['view'].nunique()} directions x {lit['context'].nunique()} lit contexts)")  # fmt: skip
    rows = order.iloc[taken]
    return pd.DataFrame({"true_anomaly": rows["true_anomaly"].to_numpy(float), "view_x": views[taken, 0],
                         "view_y": views[taken, 1], "view_z": views[taken, 2],
                         "sun_x": rows["sun_x"].to_numpy(float), "sun_y": rows["sun_y"].to_numpy(float),
                         "sun_z": rows["sun_z"].to_numpy(float), "context": rows["context"].to_numpy(int),
                         "view": rows["view"].to_numpy(int), "reward_seen": rows["reward"].to_numpy(float)})  # fmt: skip


CAMERA_CACHE_BYTES = 3 * 1024**3 // 2
"""The tensors of the lattice cameras :class:`FisherGreedy` keeps between evaluations: 1.5 GiB, so
that the default coarse model's 200 views (1.06 GB of tensors, about 1.4 GB of memory) are all
kept, and a larger model or image (config/paper.yaml: 256 px) keeps what fits beside the control
job's 4 GB (workflow/stages.yaml)."""


def _tensor_bytes(x) -> int:
    """Bytes of the tensors inside ``x`` (nested dicts, lists and tuples)."""
    import torch

    if torch.is_tensor(x):
        return x.numel() * x.element_size()
    if isinstance(x, dict):
        return sum(map(_tensor_bytes, x.values()))
    if isinstance(x, (list, tuple)):
        return sum(map(_tensor_bytes, x))
    return 0


class FisherGreedy:
    """FisherRF's greedy selection from a ``fisher_grid`` stage folder (:mod:`splatrl.reward.fisher`)
    and the GS model it was computed on: :meth:`select` gives the views of
    :func:`~splatrl.reward.fisher.fisher_greedy_views`, each pair's Fisher diagonal recomputed at the
    grid's lattice camera and Sun context (the grid keeps only its EIG), against the folder's H_train
    with the grid's own prior λ and excluded parameters (its ``grid_meta.json``)."""

    def __init__(self, grid_dir: Path, gs_dir: Path, dataset_dir: Path):
        import torch

        from splatrl.core.stagefiles import read_stage_json
        from splatrl.gs.model import MODEL_FILE, GaussianModel
        from splatrl.render.dataset import read_meta
        from splatrl.reward.evaluate import load_psnr_grid
        from splatrl.reward.fisher import FISHER_COLUMNS, FISHER_GRID_FILE, H_TRAIN_FILE, ViewFisher, selected_mask
        from splatrl.reward.lattice import lattice_cameras
        from splatrl.reward.psnr import GRID_META_FILE

        grid_dir = Path(grid_dir)
        self.grid = load_psnr_grid(grid_dir, FISHER_GRID_FILE, FISHER_COLUMNS)
        meta = read_stage_json(grid_dir / GRID_META_FILE, "the grid's settings (JSON with psnr_grid, fisher_grid, width, height)")
        self.prior_lambda = float(meta["fisher_grid"]["prior_lambda"])
        self.vf = ViewFisher(GaussianModel.load(Path(gs_dir) / MODEL_FILE, device="cpu"))
        self.keep = selected_mask(self.vf, meta["fisher_grid"]["exclude"])
        self.width, self.height = int(meta["width"]), int(meta["height"])
        views, self.camera = lattice_cameras(read_meta(dataset_dir), int(meta["psnr_grid"]["n_views"]),
                                             self.width, self.height)  # fmt: skip
        got = self.grid.groupby("view")[["view_x", "view_y", "view_z"]].first().to_numpy(float)
        if got.shape != views.shape or not np.allclose(got, views, atol=1e-6):
            raise ValueError(f"{grid_dir / FISHER_GRID_FILE}: its view directions are not the lattice's "
                             f"({len(views)} views of the dataset {dataset_dir})")  # fmt: skip
        self.views = views
        self.suns = {int(c): np.asarray(g[["sun_x", "sun_y", "sun_z"]].iloc[0], float)
                     for c, g in self.grid.groupby("context")}  # fmt: skip
        path = grid_dir / H_TRAIN_FILE
        try:
            h = torch.load(path, map_location="cpu", weights_only=True)
            self.H_train = self.vf.params_to_flat(h)
        except (OSError, RuntimeError, KeyError) as e:
            raise stage_file_error(path, f"H_train of the fisher grid's model ({self.vf.N} Gaussians, parameters "
                                         f"{list(self.vf.layout)})", e) from e  # fmt: skip
        if self.H_train.shape != (self.vf.N, self.vf.P):
            raise stage_file_error(path, f"H_train [{self.vf.N}, {self.vf.P}]", f"shape {tuple(self.H_train.shape)}")
        self._cam: dict[int, tuple[dict, int]] = {}  # view -> (camera, its tensors' bytes), oldest first
        self._cam_bytes = 0

    def fisher_of(self, context: int, view: int):
        """The flat Fisher diagonal [N, P] of lattice pair (``context``, ``view``). The view's
        camera (projection, compositing forward, Jacobians: the same for every Sun context) is
        kept, least recently used first out, while the cameras held stay within
        :data:`CAMERA_CACHE_BYTES`: the lazy greedy evaluates pairs in EIG order, which walks
        across views, so a cache of one view recomputed a camera at almost every evaluation."""
        entry = self._cam.pop(view, None)
        if entry is None:
            cam = self.vf.camera(*self.camera(self.views[view]), self.width, self.height)
            entry = (cam, _tensor_bytes(cam))
            self._cam_bytes += entry[1]
        self._cam[view] = entry  # the most recent last
        while len(self._cam) > 1 and self._cam_bytes > CAMERA_CACHE_BYTES:
            self._cam_bytes -= self._cam.pop(next(iter(self._cam)))[1]
        return self.vf.diagonal(entry[0], self.suns[context])

    def select(self, n: int, novelty_deg: float) -> pd.DataFrame:
        """The ``n`` views of :func:`~splatrl.reward.fisher.fisher_greedy_views` (columns as
        :func:`oracle_views`'s, plus ``eig_gain``)."""
        from splatrl.gs import raster
        from splatrl.reward.fisher import fisher_greedy_views

        with raster.render_threads():
            return fisher_greedy_views(self.grid, n, novelty_deg, self.H_train, self.fisher_of, self.prior_lambda,
                                       self.keep)  # fmt: skip


def control_captures(kind: str, n: int, novelty_deg: float, seed: int, orbit: OrbitConfig | None = None,
                     grid: pd.DataFrame | None = None, greedy: FisherGreedy | None = None) -> tuple[pd.DataFrame, dict]:  # fmt: skip
    """The ``n`` capture requests of a control of ``kind`` and what to report of their choice.

    ``random`` needs ``orbit`` (:func:`random_views`, seeded by ``seed``), ``oracle`` the coarse
    model's PSNR ``grid`` (:func:`oracle_views`), ``fisher_greedy`` a :class:`FisherGreedy`.
    Returns (requests: true_anomaly, view_x..z, sun_x..z, with ``step`` 0..n-1, ``delta_v_used`` 0
    and ``forced`` 0; extra ``metrics.json`` fields: for the references the mean grid reward of the
    chosen pairs and their Sun contexts, for fisher-greedy also each pick's EIG when taken).
    """
    if kind not in CONTROL_RULES:
        raise ValueError(f"control: variant kind must be one of {CONTROL_RULES}, got {kind!r}")
    extra = {}
    if kind == "random":
        caps = random_views(n, novelty_deg, orbit, seed)
    else:
        if kind == "oracle":
            chosen = oracle_views(grid, n, novelty_deg)
        else:
            chosen = greedy.select(n, novelty_deg)
            extra["eig_gain"] = [float(g) for g in chosen["eig_gain"]]
            chosen = chosen.drop(columns=["eig_gain"])
        extra.update(mean_reward_seen=float(chosen["reward_seen"].mean()),
                     contexts_used=sorted({int(c) for c in chosen["context"]}))  # fmt: skip
        caps = chosen.drop(columns=["context", "view"])
    return caps.assign(step=np.arange(len(caps)), delta_v_used=0.0, forced=0), extra
