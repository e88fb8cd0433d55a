"""Reward-model interface of the Splat-RL environment, eq. (14), and its built-in default.

The Sun-conditioned SH model of the reward stage (``splatrl.reward``) implements
:class:`RewardMap`: ĉ(s) = f_θ(s) gives 25 real-SH coefficients (degree 4, eq. 5) and
r̂_GS(s, v) = clip(y(v)ᵀ ĉ(s), 0, 1) (eq. 6). :class:`SyntheticRewardMap` is a documented
analytic field in the same basis, used when an env is built without a trained model.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from splatrl.core.sh import real_sh_basis

SH_DEGREE = 4
N_COEFFS = (SH_DEGREE + 1) ** 2  # 25


@runtime_checkable
class RewardMap(Protocol):
    """What the Splat-RL env needs from a reward model (both methods are batched, numpy in and out)."""

    def reward(self, sun_dirs: np.ndarray, view_dirs: np.ndarray) -> np.ndarray:
        """Predicted reward r̂_GS in [0, 1], shape [N], for body-frame unit Sun directions
        ``sun_dirs`` [N, 3] and target→chaser unit view directions ``view_dirs`` [N, 3]."""
        ...

    def coefficients(self, sun_dirs: np.ndarray) -> np.ndarray:
        """Degree-4 real-SH coefficients ĉ(s), shape [N, 25] (docs/conventions.md order), for ``sun_dirs`` [N, 3]."""
        ...


def _zonal_legendre(profile, degree: int, n_quad: int = 64) -> np.ndarray:
    """Legendre coefficients a_l = (2l+1)/2 ∫ g(t) P_l(t) dt, l ≤ degree, of a profile g on [-1, 1].

    Gauss–Legendre quadrature with ``n_quad`` nodes; Σ_l a_l P_l is the degree-``degree`` band limit of g.
    """
    t, wq = np.polynomial.legendre.leggauss(n_quad)
    g = profile(t)
    return np.array(
        [(2 * l + 1) / 2.0 * np.sum(wq * g * np.polynomial.legendre.Legendre.basis(l)(t)) for l in range(degree + 1)]
    )


def _sh_gains(legendre: np.ndarray) -> np.ndarray:
    """Funk–Hecke gains per SH column [(L+1)^2]: g(v·w) = Σ_lm gain_l Y_lm(w) Y_lm(v), gain_l = 4π a_l/(2l+1)."""
    return np.concatenate([np.full(2 * l + 1, 4.0 * np.pi * a / (2 * l + 1)) for l, a in enumerate(legendre)])


class SyntheticRewardMap:
    """Analytic Sun-dependent reconstruction-error field, band-limited to degree 4 real SH.

    The field mimics what the coarse GS model gets wrong (docs/conventions.md, target geometry):

        f(s, v) = a_w exp(κ (v·w − 1)) + a_s ((1 − v·s) / 2)²,

    a lobe of high error around the withheld view region centred on ``withheld_dir`` w (the +z
    solar wing by default), plus a Sun term that is largest for back-lit views (chaser on the
    anti-Sun side, v·s = −1, where the model saw little lit texture) and zero with the Sun behind
    the camera. Both terms are zonal, so their SH coefficients follow in closed form from the
    Funk–Hecke theorem; the model's field is the degree-4 truncation y(v)ᵀ ĉ(s) (the Sun term is
    exact, being quadratic), and r̂ = clip(y(v)ᵀ ĉ(s), 0, 1) as in eq. (6).

    Args:
        withheld_dir: [3] direction of the high-error lobe (normalised here).
        lobe_weight: a_w ≥ 0.  lobe_sharpness: κ > 0 (≈ 1/κ rad² lobe variance).
        backlit_weight: a_s ≥ 0.
    """

    def __init__(
        self,
        withheld_dir=(0.0, 0.0, 1.0),
        lobe_weight: float = 0.7,
        lobe_sharpness: float = 4.0,
        backlit_weight: float = 0.5,
    ) -> None:
        w = np.asarray(withheld_dir, dtype=np.float64).reshape(-1)
        if w.shape != (3,) or not np.all(np.isfinite(w)) or np.linalg.norm(w) == 0:
            raise ValueError(f"withheld_dir must be a finite non-zero 3-vector, got {withheld_dir!r}")
        for name, v in (("lobe_weight", lobe_weight), ("backlit_weight", backlit_weight)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        if not (np.isfinite(lobe_sharpness) and lobe_sharpness > 0):
            raise ValueError(f"lobe_sharpness must be > 0, got {lobe_sharpness!r}")
        self.withheld_dir = w / np.linalg.norm(w)
        self._lobe_legendre = lobe_weight * _zonal_legendre(lambda t: np.exp(lobe_sharpness * (t - 1.0)), SH_DEGREE)
        self._backlit_legendre = backlit_weight * _zonal_legendre(lambda t: ((1.0 - t) / 2.0) ** 2, SH_DEGREE)
        self._backlit_gains = _sh_gains(self._backlit_legendre)
        # Power-series forms, highest degree first, for a cheap Horner evaluation in reward().
        leg2poly = np.polynomial.legendre.leg2poly
        self._lobe_poly = leg2poly(self._lobe_legendre)[::-1].tolist()
        self._backlit_poly = leg2poly(self._backlit_legendre)[::-1].tolist()
        # The lobe does not depend on the Sun: one constant coefficient vector.
        self._lobe_coeffs = _sh_gains(self._lobe_legendre) * real_sh_basis(self.withheld_dir[None], SH_DEGREE)[0]

    def coefficients(self, sun_dirs: np.ndarray) -> np.ndarray:
        """ĉ(s) [N, 25] for unit ``sun_dirs`` [N, 3]."""
        s = _as_dirs(sun_dirs, "sun_dirs")
        return self._lobe_coeffs + self._backlit_gains * real_sh_basis(s, SH_DEGREE)

    def reward(self, sun_dirs: np.ndarray, view_dirs: np.ndarray) -> np.ndarray:
        """r̂_GS(s, v) = clip(y(v)ᵀ ĉ(s), 0, 1), shape [N].

        Evaluated through the addition theorem, y(v)ᵀ(gain ⊙ y(w)) = Σ_l a_l P_l(v·w), which is the
        same number as the SH dot product at a fraction of the cost for single captures.
        """
        v = _as_dirs(view_dirs, "view_dirs")
        s = _as_dirs(sun_dirs, "sun_dirs")
        if s.shape[0] != v.shape[0]:
            raise ValueError(f"sun_dirs has {s.shape[0]} rows but view_dirs has {v.shape[0]}")
        f = _horner(self._lobe_poly, v @ self.withheld_dir) + _horner(self._backlit_poly, np.sum(v * s, axis=1))
        return np.clip(f, 0.0, 1.0)


def _horner(coeffs_high_first: list[float], t: np.ndarray) -> np.ndarray:
    out = np.full_like(t, coeffs_high_first[0])
    for c in coeffs_high_first[1:]:
        out = out * t + c
    return out


def _as_dirs(d, name: str) -> np.ndarray:
    d = np.asarray(d, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3:
        raise ValueError(f"{name} must have shape [N, 3], got {d.shape}")
    return d


def image_reward(
    model: RewardMap,
    requested: np.ndarray,
    valid: np.ndarray,
    novel: np.ndarray,
    sun_dirs: np.ndarray,
    view_dirs: np.ndarray,
) -> np.ndarray:
    """Splat-RL image reward, eq. (14): r = I_cap I_valid I_novel r̂_GS(s, v), shape [N].

    ``requested``, ``valid``, ``novel`` are bool [N]; the model is queried only where all three hold.
    """
    ok = np.asarray(requested, bool) & np.asarray(valid, bool) & np.asarray(novel, bool)
    out = np.zeros(ok.shape)
    if ok.any():
        out[ok] = np.asarray(model.reward(np.asarray(sun_dirs)[ok], np.asarray(view_dirs)[ok]), dtype=np.float64)
    return out
