"""Typed configs of the two reward stages, built from the YAML sections ``psnr_grid`` and ``reward_model``.

Every field carries the paper's value as its default (section "PSNR-Derived Reward" and
"Spherical-Harmonics"); :meth:`from_dict` rejects unknown keys by name and checks ranges, so a
typo in the YAML fails before any rendering or training starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from splatrl.config import Section


def _check_int(name: str, value, lo: int, hi: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} must be an integer {rng}, got {value!r}")


def _check_positive(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class PSNRGridConfig(Section):
    """Config of stage ``psnr_grid`` (eqs. 9–10)."""

    section: ClassVar[str] = "psnr_grid"

    n_views: int = 200
    """Full-sphere view directions per Sun context (Fibonacci lattice), >= 1. Paper: 200."""
    psnr_low_db: float = 20.0
    """PSNR [dB] at or below which the reward is 1 (eq. 10). Paper: 20."""
    psnr_high_db: float = 35.0
    """PSNR [dB] at or above which the reward is 0 (eq. 10); must exceed ``psnr_low_db``. Paper: 35."""
    width: int | None = None
    """Render width [px], >= 8; None uses the dataset's ``meta.json`` width."""
    height: int | None = None
    """Render height [px], >= 8; None uses the dataset's ``meta.json`` height."""

    def __post_init__(self):
        _check_int("psnr_grid.n_views", self.n_views, 1)
        for name in ("psnr_low_db", "psnr_high_db"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"psnr_grid.{name} must be a number, got {v!r}")
        if not self.psnr_high_db > self.psnr_low_db:
            raise ValueError(
                f"psnr_grid.psnr_high_db ({self.psnr_high_db}) must exceed psnr_low_db ({self.psnr_low_db})"
            )
        for name in ("width", "height"):
            v = getattr(self, name)
            if v is not None:
                _check_int(f"psnr_grid.{name}", v, 8)


@dataclass(frozen=True)
class RewardModelConfig(Section):
    """Config of stage ``reward_model``: the Sun-conditioned SH MLP of eqs. (5)–(6)."""

    section: ClassVar[str] = "reward_model"

    degree: int = 4
    """Maximum SH degree L in [0, 8]; (L+1)² coefficients. Paper: 4 (25 coefficients)."""
    hidden: int = 64
    """Width of each hidden layer, >= 1. Paper: 64."""
    layers: int = 3
    """Number of hidden layers (SiLU after each), >= 1. Paper: 3."""
    lr: float = 3e-3
    """AdamW learning rate, > 0. Paper: 3e-3."""
    weight_decay: float = 1e-5
    """AdamW decoupled weight decay, >= 0. Paper: 1e-5."""
    epochs: int = 5000
    """Full-batch training epochs, >= 1. Paper: 5000."""
    val_contexts: list[int] = field(default_factory=lambda: [0, 6, 12, 18])
    """Sun-context indices held out for validation (may be empty; at least one context must remain
    for training). Paper: {0, 6, 12, 18}."""
    eclipse_gate: bool = True
    """Give Sun directions in eclipse (body-frame test from the orbit altitude) all-zero
    coefficients, i.e. the paper's zero eclipse reward, and fit the MLP to the lit contexts only.
    The paper fits one MLP to all 20 contexts (False); True spares the smooth MLP the step at the
    eclipse boundary, which otherwise bends its prediction at the neighbouring lit contexts. The fit
    report scores both settings."""

    def __post_init__(self):
        _check_int("reward_model.degree", self.degree, 0, 8)
        _check_int("reward_model.hidden", self.hidden, 1)
        _check_int("reward_model.layers", self.layers, 1)
        _check_int("reward_model.epochs", self.epochs, 1)
        _check_positive("reward_model.lr", self.lr)
        wd = self.weight_decay
        if isinstance(wd, bool) or not isinstance(wd, (int, float)) or wd < 0:
            raise ValueError(f"reward_model.weight_decay must be a number >= 0, got {wd!r}")
        vc = self.val_contexts
        if not isinstance(vc, (list, tuple)):
            raise ValueError(f"reward_model.val_contexts must be a list of context indices, got {vc!r}")
        for i in vc:
            _check_int("reward_model.val_contexts[]", i, 0)
        if len(set(vc)) != len(vc):
            raise ValueError(f"reward_model.val_contexts has repeated indices: {list(vc)}")
        object.__setattr__(self, "val_contexts", [int(i) for i in vc])
        if not isinstance(self.eclipse_gate, bool):
            raise ValueError(f"reward_model.eclipse_gate must be true or false, got {self.eclipse_gate!r}")
