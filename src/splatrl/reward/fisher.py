"""Information-gain grid: FisherRF's expected information gain of a view (Jiang, Lei and Daniilidis,
ECCV 2024) on the PSNR grid's lattice of Sun contexts × view directions, from the coarse GS model,
and FisherRF's greedy view selection on it (the ``fisher-greedy`` upper reference of issue 34).

**Fisher diagonal of a view.** Under FisherRF's diagonal Laplace approximation the information a
view (camera, Sun) carries about parameter θ is H(θ) = Σ_p Σ_ch (∂C_p,ch / ∂θ)², the sum over its
pixels p and colour channels ch of the squared derivative of the rendered colour (background black,
as every grid renders). It is computed by the project's own C kernels
(:func:`splatrl.gs.raster.composite_fisher`: a compositing backward that accumulates, per Gaussian,
the second moments of the per-pixel derivatives instead of their loss-weighted sum) and the
per-Gaussian Jacobians of the projection and of the Sun-conditioned colour (:func:`fisher_diagonal`),
exactly: at a pixel a Gaussian's screen-space values and colour each enter C_p,ch through one term,
and the parameters through per-Gaussian Jacobians, so each (p, ch) derivative of a parameter is
J_z·u + J_col·w, squared as a whole (the mean enters both through the projection and through the
view direction of the colour; the cross term is kept).

**Parameters** (:data:`PARAMS`): all of the model's, as FisherRF's (which uses every Gaussian
parameter: means, scales, rotations, opacities, colour coefficients; its code's default
``--filter_out_grad rotation`` leaves the rotations out, ``fisher_grid.exclude`` does the same
here): the geometry ``means`` [3], ``log_scales`` [3], ``quats`` [4], ``opacity_logits`` [1] and
the Sun-conditioned colour ``albedo_logits`` [3], ``normals`` [3], ``sun_vis`` [(Lv+1)²],
``specular_logits`` [1], ``sh_rest`` [(L+1)²-1, 3] ("sh" appearance: ``sh_dc`` and ``sh_rest``), in
the model's own parameterisation (the raw tensors the optimizer steps).

**EIG.** H_train = Σ of the Fisher diagonals of the coarse model's training views (the dataset's
``train`` split; eclipse views carry none: the image is black whatever the parameters). For a
lattice pair (s, v): EIG(s, v) = Σ_θ H_(s,v)(θ) / (H_train(θ) + λ), λ = ``fisher_grid.prior_lambda``
(FisherRF's ``--reg_lambda``, 1e-6 in its code). Eclipse pairs are not computed: EIG NaN, reward 0.
The grid never forms H_(s,v) [N, P] (:meth:`ViewFisher.eig`): with weights W = 1/(H_train + λ) (0
on the excluded columns) the EIG of a pair is per Gaussian <M, G> + S Σ_θ W_θ Σ_ch Jc_ch,θ² + the
means' cross term, where G = Jz diag(W) Jzᵀ [6, 6] depends on the camera alone (computed once per
view, :meth:`ViewFisher.weighted_camera`) and the colour's terms come from one C pass
(:meth:`splatrl.gs.model.GaussianModel.sun_colors_fisher`); H_train and the greedy selection use
the full diagonals (:meth:`ViewFisher.diagonal`).

**Reward.** Eq. (10) maps PSNR [dB], a log-scale quantity, linearly between two bounds and clips;
the same map is applied to g = 10·log10(EIG) (EIG spans orders of magnitude: a Gaussian never seen
in training contributes H/λ), with bounds the ``reward_low_quantile`` and ``reward_high_quantile``
quantiles of g over the lit pairs: reward = clip((g − g_low) / (g_high − g_low), 0, 1), 1 for the
views of the most information (as eq. 10 gives 1 to the worst-reconstructed).

**Table** (:data:`FISHER_COLUMNS`, file :data:`FISHER_GRID_FILE`): one row per (context, view) in
the PSNR grid's order and lattice columns, so that :func:`splatrl.reward.evaluate.load_psnr_grid`
(``file=FISHER_GRID_FILE, columns=FISHER_COLUMNS``) and the reward model's Sun-conditioned SH fit
read it as a field as they read ``geo_grid.csv`` (variant field ``"geometry"``).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd
import torch

FISHER_GRID_FILE = "fisher_grid.csv"
"""The information-gain grid in a stage folder (a ``grid_meta.json`` beside it, as the PSNR grid's)."""
H_TRAIN_FILE = "fisher_h_train.pt"
"""H_train (dict parameter name → tensor) beside it, for the greedy selection."""
FISHER_COLUMNS = [
    "context", "true_anomaly", "eclipse", "sun_x", "sun_y", "sun_z",
    "view", "view_x", "view_y", "view_z", "eig", "eig_db", "reward",
]  # fmt: skip
"""Columns of ``fisher_grid.csv``: the PSNR grid's lattice columns, EIG, 10·log10(EIG) and the reward."""
GEOMETRY = ("means", "log_scales", "quats", "opacity_logits")
"""Parameters that enter through the projection and the opacity (the rest: through the colour)."""


def param_names(model) -> tuple[str, ...]:
    """:data:`PARAMS` of ``model``: all its parameters (:data:`splatrl.gs.model.PARAM_NAMES`)."""
    from splatrl.gs.model import PARAM_NAMES

    return PARAM_NAMES[model.appearance]


class ViewFisher:
    """Fisher diagonals of one GS model (:class:`splatrl.gs.model.GaussianModel`, CPU, C backend)
    at many (camera, Sun) pairs: :meth:`camera` projects a camera once (with the projection's
    per-Gaussian Jacobian), :meth:`diagonal` gives the flat Fisher diagonal [N, P] of a Sun
    direction at it, :meth:`eig` its EIG against weights fixed per camera (:meth:`weighted_camera`)
    without forming it. Columns: :attr:`layout` (name → column slice), in :func:`param_names` order."""

    def __init__(self, model):
        from splatrl.gs.model import SUN_COLOR_PARAMS
        from splatrl.gs.raster import resolve_backend

        if model.means.is_cuda or resolve_backend(model.backend, model.means.device) != "cpu":
            raise ValueError("the Fisher grid needs a model on the CPU with the C backend (backend 'cpu' or 'auto')")
        self.model = model
        self.names = param_names(model)
        self.layout, col = {}, 0
        for name in self.names:
            width = int(np.prod(getattr(model, name).shape[1:], dtype=np.int64))
            self.layout[name] = slice(col, col + width)
            col += width
        self.P, self.N = col, model.num_gaussians
        with torch.no_grad():
            self.opacities = model.opacities.detach().float().contiguous()
        # compact Jacobian columns: the geometry's (means first) and the colour's (means first: the
        # view direction; "sun": in the C kernel's order, splatrl.gs.model.SUN_COLOR_PARAMS)
        self.colour_params = (list(SUN_COLOR_PARAMS) if model.appearance == "sun"
                              else [n for n in self.names if n not in GEOMETRY[1:]])  # fmt: skip
        self.geo_cols = self._columns(("means", "quats", "log_scales", "opacity_logits"))
        self.col_cols = self._columns(self.colour_params)

    def _columns(self, names) -> torch.Tensor:
        return torch.cat([torch.arange(self.layout[n].start, self.layout[n].stop) for n in names])

    def flat_to_params(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """A flat [N, P] diagonal as parameter name → tensor of that parameter's shape."""
        return {n: flat[:, s].reshape(getattr(self.model, n).shape) for n, s in self.layout.items()}

    def params_to_flat(self, params: dict[str, torch.Tensor]) -> torch.Tensor:
        """The inverse of :meth:`flat_to_params`: name → tensor (e.g. a saved :data:`H_TRAIN_FILE`)
        as a flat float32 [N, P] in :attr:`layout` order (KeyError for a missing parameter)."""
        return torch.cat([params[n].reshape(self.N, -1).float() for n in self.layout], 1)

    def camera(self, viewmat, K, width: int, height: int) -> dict:
        """The projection of camera (viewmat [4,4], K [3,3]) at width × height px: the C
        projection and tile lists, the compositing forward's transmittance and stopping positions
        (``forward``, :func:`splatrl.gs.raster.fisher_forward`: they do not depend on the colours, so
        one serves every Sun direction) and Jz [N, 6, G] = ∂(mx, my, conic a, b, c, opacity)/∂θ
        over the geometry's columns :attr:`geo_cols` (means, quats, log_scales, opacity_logits)."""
        from splatrl.gs.raster import fisher_forward, project_autograd

        m = self.model
        vm, Kt, center = m.camera_tensors(viewmat, K)
        means = m.means.detach().clone().requires_grad_(True)
        quats = m.quats.detach().clone().requires_grad_(True)
        log_scales = m.log_scales.detach().clone().requires_grad_(True)
        with torch.enable_grad():
            proj = project_autograd(means, quats, torch.exp(log_scales), self.opacities, vm, Kt, width, height)
            m2, cn = proj["means2d"], proj["conics"]
            z = [m2[:, 0], m2[:, 1], cn[:, 0], cn[:, 1], cn[:, 2]]
            Jz = torch.zeros(self.N, 6, len(self.geo_cols))  # columns: self.geo_cols
            for i, zi in enumerate(z):
                grads = torch.autograd.grad(zi.sum(), [means, quats, log_scales], retain_graph=i < len(z) - 1)
                Jz[:, i, :10] = torch.cat(grads, 1)
        op = self.opacities
        Jz[:, 5, 10] = op * (1 - op)
        proj.update(means2d=m2.detach().contiguous(), conics=cn.detach().contiguous(), depths=proj["depths"].detach())
        return {"proj": proj, "forward": fisher_forward(proj, self.opacities, width, height), "Jz": Jz,
                "center": center, "width": int(width), "height": int(height)}  # fmt: skip

    def colour_terms(self, center: torch.Tensor, sun: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The colours at camera centre ``center`` and unit Sun ``sun`` and what the Fisher diagonal
        needs of their Jacobian Jc [N, 3, Pc] = ∂col_ch/∂θ over the colour's columns :attr:`col_cols`:
        (colours [N,3], Σ_ch Jc_ch² [N, Pc], ∂col_ch/∂mean [N, 3, 3]). "sun": the C backward once per
        channel in one pass (:meth:`splatrl.gs.model.GaussianModel.sun_colors_fisher`); "sh" (the
        linear SH colours, kept for comparison): torch autograd, one backward pass per channel."""
        m = self.model
        if m.appearance == "sun":
            return m.sun_colors_fisher(center, sun)
        Jc = torch.zeros(self.N, 3, len(self.col_cols))
        with torch.enable_grad():
            col = m.colors(center, sun)
            tensors = [getattr(m, n) for n in self.colour_params]
            for ch in range(3):
                grads = torch.autograd.grad(col[:, ch].sum(), tensors, retain_graph=ch < 2, allow_unused=True)
                Jc[:, ch] = torch.cat([torch.zeros(self.N, int(np.prod(t.shape[1:]))) if g is None else g.reshape(self.N, -1)
                                       for g, t in zip(grads, tensors)], 1)  # fmt: skip
        return col.detach().float().contiguous(), (Jc * Jc).sum(1), Jc[:, :, :3]

    def diagonal(self, cam: dict, sun_dir) -> torch.Tensor:
        """The flat Fisher diagonal [N, P] of the view ``cam`` (:meth:`camera`) under ``sun_dir`` [3]."""
        from splatrl.gs.raster import composite_fisher, fisher_full

        col, sq, jm = self.colour_terms(cam["center"], self.model.sun_tensor(sun_dir))
        f = composite_fisher(cam["proj"], self.opacities, col, cam["width"], cam["height"], forward=cam["forward"])
        Jz = cam["Jz"]
        # Σ_{p,ch} (Jz·u + Jc_ch w)² = Jzᵀ M Jz + 2 Σ_ch Jzᵀ X_ch Jc_ch + S Σ_ch Jc_ch²; only the
        # means are in both Jacobians (the first 3 columns of each), so only they have the cross term
        H = torch.zeros(self.N, self.P)
        H.index_copy_(1, self.geo_cols, _geometry_diagonal(fisher_full(f["M21"]), Jz))
        H.index_add_(1, self.col_cols, f["S"][:, None] * sq)
        H[:, self.layout["means"]] += 2.0 * (torch.bmm(f["X"][:, :, :5], Jz[:, :5, :3]) * jm).sum(1)
        return H.clamp_min_(0.0)  # rounding of the cross term can leave -0 ulp where the sum is 0

    def eig_weights(self, H_train: torch.Tensor, prior_lambda: float, keep: torch.Tensor | None = None) -> dict:
        """The EIG's weights W = 1 / (H_train + λ) [N, P] on the columns ``keep`` (all when None), 0
        on the others (EIG(view) = Σ W·H_view), over the Jacobians' columns as
        :meth:`weighted_camera` takes them, gathered once per grid: ``geo`` [N, 11] (:attr:`geo_cols`)
        and ``colour`` [N, Pc] (:attr:`col_cols`)."""
        W = 1.0 / (H_train + float(prior_lambda))
        if keep is not None:
            W = W * keep.to(W.dtype)
        return {"geo": W.index_select(1, self.geo_cols), "colour": W.index_select(1, self.col_cols)}

    def weighted_camera(self, cam: dict, W: dict) -> dict:
        """:meth:`camera`'s ``cam`` with what :meth:`eig` needs of the weights ``W``
        (:meth:`eig_weights`) at this camera, computed once for all its Sun directions:
        ``G21`` [N,21], the upper triangle (:data:`splatrl.gs.raster.FISHER_TRIU`) of G = Jz
        diag(W_geo) Jzᵀ [N,6,6] with its off-diagonal entries doubled (Σ_θ W_θ (Jzᵀ M Jz)_θθ =
        <M, G> = Σ of the packed M21 times G21), ``JzW`` [N,5,3] = the means' columns of Jz times
        their weights (the cross term; the opacity's row is 0 there) and ``Wc`` [N, Pc], the
        colour's weights."""
        from splatrl.gs.raster import FISHER_TRIU

        Jz = cam["Jz"]
        JzW = Jz * W["geo"][:, None, :]
        G = torch.bmm(JzW, Jz.transpose(1, 2))[:, FISHER_TRIU[0], FISHER_TRIU[1]]
        G[:, FISHER_TRIU[0] != FISHER_TRIU[1]] *= 2.0
        return {**cam, "G21": G, "JzW": JzW[:, :5, :3].contiguous(), "Wc": W["colour"]}

    def eig(self, wcam: dict, sun_dir) -> float:
        """EIG = Σ_θ W_θ H_θ of the view ``wcam`` (:meth:`weighted_camera`) under ``sun_dir`` [3]
        without the diagonal H [N, P] of :meth:`diagonal`: per Gaussian the geometry's <M, G> (over
        the packed triangles), the colour's S Σ_θ W_θ Σ_ch Jc_ch,θ² and the cross term 2 Σ_ch Σ_j
        W_j Jc_ch,j (X_ch Jz_j) over the means' columns j, summed in float64. The same sum as
        ``eig(diagonal(...), H_train, λ, keep)`` to float32 rounding (there each H_θ is clamped at
        0, which removes only the -0 ulp that rounding of the cross term can leave where the exact
        sum is 0)."""
        from splatrl.gs.raster import composite_fisher

        col, sq, jm = self.colour_terms(wcam["center"], self.model.sun_tensor(sun_dir))
        f = composite_fisher(wcam["proj"], self.opacities, col, wcam["width"], wcam["height"], forward=wcam["forward"])
        per = (f["M21"] * wcam["G21"]).sum(1)
        per += f["S"] * (sq * wcam["Wc"]).sum(1)
        per += 2.0 * (torch.bmm(f["X"][:, :, :5], wcam["JzW"]) * jm).sum((1, 2))
        return float(per.sum(dtype=torch.float64))


def _geometry_diagonal(M: torch.Tensor, Jz: torch.Tensor) -> torch.Tensor:
    """diag(Jzᵀ M Jz) [N, 11] per Gaussian (M [N,6,6], Jz [N,6,11] of :meth:`ViewFisher.camera`) over
    the blocks of Jz that are not 0 by construction: the screen position (rows 0-1) depends on the
    means (columns 0-2) alone and the opacity (row 5) on the opacity logit (column 10) alone, so the
    means' columns take rows 0-4, the quats' and scales' (3-9) the conic's rows 2-4 and the
    opacity's M_55 (the same products as the whole bmm less its exact zeros, at half its cost)."""
    out = torch.empty(Jz.shape[0], Jz.shape[2])
    A, B = Jz[:, :5, :3], Jz[:, 2:5, 3:10]
    out[:, :3] = (A * torch.bmm(M[:, :5, :5], A)).sum(1)
    out[:, 3:10] = (B * torch.bmm(M[:, 2:5, 2:5], B)).sum(1)
    out[:, 10] = M[:, 5, 5] * Jz[:, 5, 10] ** 2
    return out


def fisher_diagonal(model, viewmat, K, width: int, height: int, sun_dir) -> dict[str, torch.Tensor]:
    """FisherRF's diagonal Fisher information of one view: per parameter of ``model`` (name →
    tensor of its shape) Σ over pixels and colour channels of (∂ rendered colour / ∂θ)², rendered
    as :meth:`GaussianModel.render` renders (black background)."""
    vf = ViewFisher(model)
    return vf.flat_to_params(vf.diagonal(vf.camera(viewmat, K, width, height), sun_dir))


def selected_mask(vf: ViewFisher, exclude: Sequence[str]) -> torch.Tensor:
    """Bool [P]: the columns of the parameters not in ``exclude`` (ValueError for an unknown name)."""
    unknown = sorted(set(exclude) - set(vf.names))
    if unknown:
        raise ValueError(f"fisher_grid.exclude: unknown parameter(s) {unknown}; the model's are {list(vf.names)}")
    keep = torch.zeros(vf.P, dtype=torch.bool)
    for name, s in vf.layout.items():
        keep[s] = name not in exclude
    return keep


def train_information(vf: ViewFisher, views, progress: bool = False) -> torch.Tensor:
    """H_train [N, P]: the Fisher diagonals of the training ``views`` (:class:`splatrl.render.dataset.Views`)
    summed; eclipse views are skipped (a black image carries no information)."""
    from tqdm.auto import tqdm

    H = torch.zeros(vf.N, vf.P)
    idx = [i for i in range(len(views.viewmats)) if not bool(views.eclipse[i])]
    for i in tqdm(idx, desc="fisher H_train", disable=not progress, mininterval=1.0):
        cam = vf.camera(views.viewmats[i], views.Ks[i], views.width, views.height)
        H += vf.diagonal(cam, views.sun_dirs[i])
    return H


def eig(H_view: torch.Tensor, H_train: torch.Tensor, prior_lambda: float, keep: torch.Tensor | None = None) -> float:
    """EIG = Σ_θ H_view(θ) / (H_train(θ) + λ) over the columns ``keep`` (all when None)."""
    ratio = H_view / (H_train + float(prior_lambda))
    return float((ratio if keep is None else ratio[:, keep]).sum(dtype=torch.float64))


def eig_reward(eig_values, low_quantile: float, high_quantile: float, lit: np.ndarray | None = None) -> np.ndarray:
    """Eq. (10)'s map applied to g = 10·log10(EIG): clip((g − g_low) / (g_high − g_low), 0, 1), with
    g_low, g_high the quantiles ``low_quantile`` < ``high_quantile`` of g over the ``lit`` entries
    (bool, default: the finite ones). NaN EIG (eclipse) gives 0; a grid of one value gives 1 where lit."""
    if not 0.0 <= low_quantile < high_quantile <= 1.0:
        raise ValueError(f"eig reward quantiles need 0 <= low < high <= 1, got {low_quantile}, {high_quantile}")
    e = np.asarray(eig_values, dtype=np.float64)
    g = 10.0 * np.log10(np.maximum(e, 1e-300))
    lit = np.isfinite(e) if lit is None else np.asarray(lit, bool) & np.isfinite(e)
    out = np.zeros_like(e)
    if not lit.any():
        return out
    lo, hi = np.quantile(g[lit], [low_quantile, high_quantile])
    out[lit] = np.clip((g[lit] - lo) / (hi - lo), 0.0, 1.0) if hi > lo else 1.0
    return out


def compute_fisher_grid(model, train_views, sun_contexts: Sequence[dict], view_dirs: np.ndarray, camera: Callable,
                        width: int, height: int, prior_lambda: float, exclude: Sequence[str],
                        low_quantile: float, high_quantile: float, progress: bool = False,
                        keep_views: bool = False) -> tuple[pd.DataFrame, dict]:  # fmt: skip
    """The information-gain grid of ``model`` over ``sun_contexts`` × ``view_dirs``.

    ``train_views``: the coarse model's training views (H_train); ``camera(view_dir) -> (viewmat,
    K)`` the lattice's (:func:`splatrl.reward.lattice.lattice_cameras`); ``prior_lambda``,
    ``exclude``, the quantiles: ``fisher_grid``'s. Returns (table with :data:`FISHER_COLUMNS` in
    context, then view order, eclipse rows EIG NaN and reward 0; info: ``H_train`` [N, P],
    ``view_fisher`` (the :class:`ViewFisher`), ``keep`` [P], seconds ``h_train_s``, ``grid_s``, and
    the number of lit pairs ``n_pairs``; with ``keep_views`` also ``H_pairs``: (context, view) →
    flat diagonal, for small grids and tests).
    """
    from tqdm.auto import tqdm

    from splatrl.gs import raster

    view_dirs = np.asarray(view_dirs, dtype=np.float64)
    vf = ViewFisher(model)
    keep = selected_mask(vf, exclude)
    info: dict = {"view_fisher": vf, "keep": keep}
    with raster.render_threads():
        t0 = time.perf_counter()
        H_train = train_information(vf, train_views, progress)
        info["h_train_s"] = time.perf_counter() - t0
        lit = [c for c in sun_contexts if not bool(c["eclipse"])]
        bar = tqdm(total=len(lit) * len(view_dirs), desc="fisher_grid", disable=not progress, mininterval=1.0)
        t0 = time.perf_counter()
        values, pairs = {}, {}
        W = vf.eig_weights(H_train, prior_lambda, keep)
        for vi, v in enumerate(view_dirs):
            viewmat, K = camera(v)
            cam = vf.weighted_camera(vf.camera(viewmat, K, width, height), W)
            for ctx in lit:
                sun = np.asarray(ctx["sun_dir"], dtype=np.float64)
                values[(int(ctx["index"]), vi)] = vf.eig(cam, sun)
                if keep_views:
                    pairs[(int(ctx["index"]), vi)] = vf.diagonal(cam, sun)
                bar.update()
        bar.close()
        info["grid_s"] = time.perf_counter() - t0
    rows = []
    for ctx in sun_contexts:
        for vi, v in enumerate(view_dirs):
            e = values.get((int(ctx["index"]), vi), np.nan)
            rows.append((int(ctx["index"]), float(ctx["true_anomaly"]), bool(ctx["eclipse"]),
                         *np.asarray(ctx["sun_dir"], dtype=np.float64), vi, *v, e))  # fmt: skip
    table = pd.DataFrame(rows, columns=FISHER_COLUMNS[:-2]).sort_values(["context", "view"], kind="stable",
                                                                          ignore_index=True)  # fmt: skip
    lit_rows = ~table["eclipse"].to_numpy(bool)
    e = table["eig"].to_numpy(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        table["eig_db"] = np.where(lit_rows, 10.0 * np.log10(e), np.nan)
    table["reward"] = eig_reward(e, low_quantile, high_quantile, lit_rows)
    info.update(H_train=H_train, n_pairs=len(values))
    if keep_views:
        info["H_pairs"] = pairs
    return table, info


def fisher_grid(cfg: dict, gs_dir: Path, dataset_dir: Path, lattice_gt_dir: Path, out: Path | None = None,
                progress: bool = False) -> tuple[pd.DataFrame, dict]:  # fmt: skip
    """The information-gain grid of a ``coarse_gs`` folder on the PSNR grid's lattice, for a stage.

    Reads ``gs_dir``/``model.pt`` (:data:`splatrl.gs.model.MODEL_FILE`), the dataset folder
    (``meta.json``: Sun contexts, range, framing, image size; the ``train`` split: H_train) and
    checks the lattice against ``lattice_gt_dir``/``lattice_gt.npz`` (the grid's views and size,
    :class:`splatrl.reward.lattice.LatticeGT`; its images are not needed). Settings: ``cfg["psnr_grid"]``
    (lattice: ``n_views``, ``width``, ``height``) and ``cfg["fisher_grid"]``
    (:class:`splatrl.reward.config.FisherGridConfig`). With ``out``, writes there
    :data:`FISHER_GRID_FILE`, ``grid_meta.json`` (as the PSNR grid's: the orbit for the reward
    model's eclipse gate, the lattice size) and :data:`H_TRAIN_FILE`. Returns (table, info) of
    :func:`compute_fisher_grid`.
    """
    from splatrl.core.io import write_json
    from splatrl.gs.model import MODEL_FILE, GaussianModel
    from splatrl.render.dataset import load_views, read_meta
    from splatrl.reward.config import FisherGridConfig
    from splatrl.reward.lattice import LatticeGT, lattice_cameras, lattice_size, lit_contexts
    from splatrl.reward.psnr import GRID_META_FILE

    lattice = {k: cfg["psnr_grid"][k] for k in ("n_views", "width", "height")}  # the lattice: all a Fisher grid reads
    fcfg = FisherGridConfig.from_dict(cfg["fisher_grid"])
    meta = read_meta(dataset_dir)
    width, height = lattice_size(cfg["psnr_grid"], meta)
    views, camera = lattice_cameras(meta, int(lattice["n_views"]), width, height)
    LatticeGT(lattice_gt_dir).check(lit_contexts(meta), views, width, height)
    model = GaussianModel.load(Path(gs_dir) / MODEL_FILE, device="cpu")
    table, info = compute_fisher_grid(model, load_views(dataset_dir, "train"), meta["sun_contexts"], views, camera,
                                      width, height, fcfg.prior_lambda, fcfg.exclude, fcfg.reward_low_quantile,
                                      fcfg.reward_high_quantile, progress=progress)  # fmt: skip
    if out is not None:
        out = Path(out)
        table.to_csv(out / FISHER_GRID_FILE, index=False, float_format="%.9g")
        write_json(out / GRID_META_FILE, {"orbit": meta["orbit"], "psnr_grid": lattice, "fisher_grid": vars(fcfg),
                                          "width": width, "height": height,
                                          "camera_distance": meta["camera_distance"],
                                          "target_radius": meta["target_radius"]})  # fmt: skip
        torch.save(info["view_fisher"].flat_to_params(info["H_train"]), out / H_TRAIN_FILE)
    return table, info


def fisher_greedy_views(grid: pd.DataFrame, n: int, novelty_deg: float, H_train: torch.Tensor,
                        fisher_of: Callable[[int, int], torch.Tensor], prior_lambda: float,
                        keep: torch.Tensor | None = None, cache_size: int = 16) -> pd.DataFrame:  # fmt: skip
    """FisherRF's greedy selection: ``n`` lit (context, view) rows of an information-gain grid.

    Repeatedly takes, among the lit rows whose view direction is at least ``novelty_deg`` from
    every view already taken (the oracle's candidate set and novelty rule,
    :func:`splatrl.rl.controls.oracle_views`), the one of largest EIG against the current H (start:
    ``H_train`` [N, P]), then adds its Fisher diagonal ``fisher_of(context, view)`` [N, P] to H.
    H only grows, so a pair's EIG only falls: the grid's ``eig`` (against H_train) and each later
    evaluation are upper bounds, and a lazy greedy (re-evaluate the best bound until it stays the
    best) picks exactly the plain greedy's views with few evaluations. Ties go to the lower context,
    then view index. ``grid``: :data:`FISHER_COLUMNS`; ``keep`` [P]: the columns summed (all when None);
``cache_size``: the diagonals kept between evaluations (a pair's does not change; the oldest is
recomputed when needed again).

    Returns, as :func:`~splatrl.rl.controls.oracle_views`: true_anomaly [rad], view_x..z, sun_x..z,
    context, view, reward_seen (the grid's reward of the pair), plus eig_gain (its EIG when taken),
    in the order taken; RuntimeError if fewer than ``n`` qualify.
    """
    import heapq

    lit = grid[~grid["eclipse"].astype(bool)].reset_index(drop=True)
    views = lit[["view_x", "view_y", "view_z"]].to_numpy(float)
    views = views / np.linalg.norm(views, axis=1, keepdims=True)
    cos_novel = math.cos(math.radians(novelty_deg))
    ctx, vid = lit["context"].to_numpy(int), lit["view"].to_numpy(int)
    # max-heap of (−bound, context, view, row, fresh-at-step)
    heap = [(-float(b), int(ctx[i]), int(vid[i]), i, -1) for i, b in enumerate(lit["eig"].to_numpy(float))]
    heapq.heapify(heap)
    H = H_train.clone()
    taken: list[int] = []
    gains: list[float] = []
    cache: dict[int, torch.Tensor] = {}
    while len(taken) < n and heap:
        neg, c, v, i, fresh = heapq.heappop(heap)
        if taken and float(np.max(views[taken] @ views[i])) > cos_novel:
            continue  # never novel again: the taken set only grows
        if fresh == len(taken):  # evaluated against the current H and still the best: take it
            taken.append(i)
            gains.append(-neg)
            H += cache.pop(i) if i in cache else fisher_of(c, v)
            continue
        Hi = cache.get(i)
        if Hi is None:
            Hi = cache[i] = fisher_of(c, v)
            if len(cache) > max(int(cache_size), 1):
                cache.pop(next(iter(cache)))
        heapq.heappush(heap, (-eig(Hi, H, prior_lambda, keep), c, v, i, len(taken)))
    if len(taken) < n:
        raise RuntimeError(f"fisher-greedy: the grid has only {len(taken)} of {n} mutually novel lit views "
                           f"({novelty_deg} deg)")  # fmt: skip
    out = lit.iloc[taken][["true_anomaly", "sun_x", "sun_y", "sun_z", "context", "view", "reward"]]
    out = out.reset_index(drop=True).rename(columns={"reward": "reward_seen"})
    out[["view_x", "view_y", "view_z"]] = views[taken]
    order = ["true_anomaly", "view_x", "view_y", "view_z", "sun_x", "sun_y", "sun_z", "context", "view", "reward_seen"]
    return out[order].assign(eig_gain=np.asarray(gains, dtype=float))
