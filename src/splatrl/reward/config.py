"""Typed configs of the two reward stages, built from the YAML sections ``psnr_grid``,
``geo_grid``, ``fisher_grid`` and ``reward_model``.

The values come from the config (the paper's are noted on each field: sections "PSNR-Derived
Reward" and "Spherical-Harmonics"); :meth:`~splatrl.config.Section.from_dict` rejects unknown and
missing keys by name and construction checks the values against the config schema and the value
rules of :mod:`splatrl.config`, so a typo in the YAML fails before any rendering or training starts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from splatrl.config import Section


@dataclass(frozen=True)
class PSNRGridConfig(Section):
    """Config of stage ``psnr_grid`` (eqs. 9–10)."""

    section: ClassVar[str] = "psnr_grid"

    n_views: int
    """Full-sphere view directions per Sun context (Fibonacci lattice), >= 1. Paper: 200."""
    psnr_low_db: float
    """PSNR [dB] at or below which the reward is 1 (eq. 10). Paper: 20."""
    psnr_high_db: float
    """PSNR [dB] at or above which the reward is 0 (eq. 10); must exceed ``psnr_low_db``. Paper: 35."""
    measure: str
    """Error measure (:data:`splatrl.reward.psnr.MEASURES`): ``image``, the paper's full-image PSNR,
    or ``target``, the PSNR over target pixels only (not dominated by the empty background)."""
    width: int | None
    """Render width [px], >= 8; None uses the dataset's ``meta.json`` width."""
    height: int | None
    """Render height [px], >= 8; None uses the dataset's ``meta.json`` height."""

@dataclass(frozen=True)
class GeoGridConfig(Section):
    """Config of the geometric error grid (:mod:`splatrl.reward.geo`), made by stage ``psnr_grid``
    on its lattice: the reward of the geometry-aware policy ``splatrl-geo``."""

    section: ClassVar[str] = "geo_grid"

    depth_tol: float
    """A GS pixel is wrong when its median depth is off the ground truth's by more than this × D,
    in (0, 1]. 0.02 D = 36 mm, about two 128-px pixel footprints at the target."""
    alpha_threshold: float
    """... or when its accumulated opacity is below this where the ground truth sees the target
    (the mesh's threshold: nothing would be fused there), in (0, 1)."""
    error_low: float
    """Lit-and-wrong share of the visible target at or below which the reward is 0, in [0, 1)."""
    error_high: float
    """... at or above which the reward is 1 (half the visible target lit and wrong), in (0, 1];
    must exceed ``error_low``."""
    median_bins: int
    """Depth bins of the GS median depth (as ``mesh.median_bins``), >= 2."""


@dataclass(frozen=True)
class FisherGridConfig(Section):
    """Config of the information-gain grid (:mod:`splatrl.reward.fisher`, FisherRF's EIG) on the
    PSNR grid's lattice: the reward of ``splatrl-fisher`` and the scores of ``fisher-greedy``."""

    section: ClassVar[str] = "fisher_grid"

    prior_lambda: float
    """λ of EIG = Σ_θ H_view(θ) / (H_train(θ) + λ), > 0: FisherRF's prior term (its code's
    ``--reg_lambda``, default 1e-6, which this keeps)."""
    exclude: list[str]
    """Model parameters left out of the sums (names of :data:`splatrl.gs.model.PARAM_NAMES`);
    empty: all of them, as FisherRF's paper (its code's default leaves out ``rotation``: ``quats`` here)."""
    reward_low_quantile: float
    """Eq. (10)'s map on 10·log10(EIG): the quantile of the lit pairs mapped to reward 0, in [0, 1)."""
    reward_high_quantile: float
    """... and to reward 1, in (0, 1]; must exceed ``reward_low_quantile``."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "exclude", list(self.exclude))  # a tuple from code stays a list


@dataclass(frozen=True)
class RewardModelConfig(Section):
    """Config of stage ``reward_model``: the Sun-conditioned SH MLP of eqs. (5)–(6)."""

    section: ClassVar[str] = "reward_model"

    degree: int
    """Maximum SH degree L in [0, 8]; (L+1)² coefficients. Paper: 4 (25 coefficients)."""
    hidden: int
    """Width of each hidden layer, >= 1. Paper: 64."""
    layers: int
    """Number of hidden layers (SiLU after each), >= 1. Paper: 3."""
    lr: float
    """AdamW learning rate, > 0. Paper: 3e-3."""
    weight_decay: float
    """AdamW decoupled weight decay, >= 0. Paper: 1e-5."""
    epochs: int
    """Full-batch training epochs, >= 1. Paper: 5000."""
    val_contexts: list[int]
    """Sun-context indices held out for validation (may be empty; at least one context must remain
    for training). Paper: {0, 6, 12, 18}."""
    eclipse_gate: bool
    """Give Sun directions in eclipse (body-frame test from the orbit altitude) all-zero
    coefficients, i.e. the paper's zero eclipse reward, and fit the MLP to the lit contexts only.
    The paper fits one MLP to all 20 contexts (False); True spares the smooth MLP the step at the
    eclipse boundary, which otherwise bends its prediction at the neighbouring lit contexts. The fit
    report scores both settings."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "val_contexts", list(self.val_contexts))  # a tuple from code stays a list
