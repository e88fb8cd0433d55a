"""Typed config of Gaussian-splatting training (YAML section ``gs``).

The values come from the config; each field notes the 3DGS paper's value (Kerbl et al. 2023; the
paper under reproduction trains 30,000 iterations with Nerfstudio's splatfacto, which uses them
too), which ``config/paper.yaml`` restores where ``config/config.yaml`` shortens the schedule for
2 CPU cores. Every schedule field is an absolute iteration count so a shorter run states its own
schedule explicitly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from splatrl.config import Section


@dataclass(frozen=True)
class GSConfig(Section):
    """Hyperparameters of :func:`splatrl.gs.train.train` (one field per hyperparameter)."""

    section: ClassVar[str] = "gs"

    iterations: int
    """Optimisation steps, one training image per step, >= 1. Paper / 3DGS: 30000."""
    appearance: str
    """Colour model: "sun" (per-Gaussian albedo, normal, Sun-visibility and specular terms lit by the
    body-frame Sun direction, plus a view-dependent SH residual) or "sh" (static view-dependent SH,
    plain 3DGS, which ignores the Sun)."""
    sh_degree: int
    """Largest degree of the view-dependent SH colour (residual in "sun" mode), 0..3. 3DGS: 3."""
    sh_degree_interval: int
    """Iterations between increases of the active SH degree (starts at 0), >= 1. 3DGS: 1000."""
    sun_vis_degree: int
    """Degree of the per-Gaussian real-SH function of the Sun direction whose sigmoid is the
    Gaussian's Sun visibility (cast shadows), 0..4. Only "sun" mode."""
    specular_exponent: float
    """Blinn-Phong exponent of the learned specular lobe ("sun" mode), > 0."""
    init: str
    """Initial point cloud: "depth" back-projects the training images' depth maps (the analogue of
    SfM points from the training images), "random" samples the bounding sphere."""
    init_points: int
    """Initial number of Gaussians, >= 1. (3DGS: the SfM points.)"""
    init_perturb_ulp: int
    """Float-level perturbation for robustness studies: every coordinate of the initial means
    (float32) moves this many units in the last place (> 0 up, < 0 down; 0: none). A 1-ulp change
    is far below any physical scale yet changes the trained model's bytes, as another machine's
    floats do, so a result that survives it does not hang on this machine's rounding."""
    init_opacity: float
    """Initial opacity, in (0, 1). 3DGS: 0.1."""
    lr_means: float
    """Initial learning rate of means, times the scene extent [m]. 3DGS: 1.6e-4."""
    lr_means_final: float
    """Final learning rate of means (exponential decay over ``iterations``), times the scene extent. 3DGS: 1.6e-6."""
    lr_scales: float
    """Learning rate of log-scales. 3DGS: 5e-3."""
    lr_quats: float
    """Learning rate of quaternions. 3DGS: 1e-3."""
    lr_opacities: float
    """Learning rate of opacity logits. 3DGS: 5e-2 (gsplat; the 3DGS code uses 2.5e-2 after its v1)."""
    lr_color: float
    """Learning rate of the base colour (SH DC, or albedo logits in "sun" mode). 3DGS: 2.5e-3."""
    lr_sh_rest: float
    """Learning rate of higher SH coefficients. 3DGS: 2.5e-3 / 20."""
    lr_normals: float
    """Learning rate of per-Gaussian normals ("sun" mode)."""
    lr_sun_vis: float
    """Learning rate of the Sun-visibility coefficients ("sun" mode)."""
    lr_specular: float
    """Learning rate of the specular-weight logits ("sun" mode)."""
    ssim_lambda: float
    """Weight λ of the D-SSIM term: loss = (1-λ)·L1 + λ·(1-SSIM), in [0, 1]. 3DGS: 0.2."""
    densify_from: int
    """First iteration of densification, >= 0. 3DGS: 500."""
    densify_until: int
    """Densification, pruning and opacity resets happen at iterations < densify_until. 3DGS: 15000."""
    densify_interval: int
    """Iterations between densification steps, >= 1. 3DGS: 100."""
    densify_grad_threshold: float
    """Mean view-space positional gradient (NDC units) above which a Gaussian is cloned/split. 3DGS: 2e-4."""
    percent_dense: float
    """Gaussians larger than this fraction of the scene extent are split, smaller ones cloned. 3DGS: 0.01."""
    prune_opacity: float
    """Gaussians with opacity below this are pruned at densification steps. 3DGS: 0.005."""
    prune_scale: float
    """Gaussians with a scale above this fraction of the scene extent are pruned (after the first
    opacity reset). 3DGS: 0.1."""
    prune_screen_px: float
    """Gaussians with a screen radius above this [px] are pruned (after the first opacity reset),
    scaled with image size from 3DGS's 20 px at ~1000 px; <= 0 disables."""
    opacity_reset_interval: int
    """Iterations between opacity resets (to 0.01), >= 1. 3DGS: 3000."""
    max_gaussians: int
    """Cap on the number of Gaussians: densification stops growing beyond it, >= 1."""
    backend: str
    """Rasterizer backend ("auto", "cpu", "torch", "gsplat"); see :func:`splatrl.gs.raster.rasterize`."""
    threads: int
    """Threads of the C rasterizer during training; 0: torch's thread count when training starts.
    PyTorch's own (small, per-image) operations run on one thread while training: measured on the
    2-core machine, their OpenMP regions cost more than they gain, and far more when the cores are
    shared with other work (80 iterations at 128 px: 3.3 s with 1 torch thread, 8.7-29 s with 2)."""
    log_interval: int
    """Iterations between rows of the training curve, >= 1."""
    eval_interval: int
    """Iterations between evaluations on ``eval_views`` in the curve (0: only at the end)."""
    checkpoint_interval: int
    """Iterations between checkpoints of the training state into the job's scratch folder, from
    which a rerun of a killed job resumes (0: none). It does not change the result (a resumed run
    ends with the same bytes on CPU), but as every value a stage reads it is part of the job key."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)
