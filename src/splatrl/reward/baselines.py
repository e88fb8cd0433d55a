"""The paper's two alternatives to the Sun-conditioned MLP, as baselines for the fit report.

* :class:`StaticSH`: one least-squares SH coefficient vector for all Sun directions ("a single
  coefficient vector ... works well for static distributions").
* :class:`InterpolatedSH`: one least-squares SH fit per training Sun context, interpolated in Sun
  direction ("a grid of SH models for different lighting conditions and interpolate between
  them"), nearest-neighbour or linear between the two nearest contexts.
"""

from __future__ import annotations

import numpy as np

from splatrl.reward.model import SHRewardMap, training_samples, unit_directions
from splatrl.core.sh import real_sh_basis

# Tikhonov weight of the least-squares fits, relative to the mean of diag(YᵀY): keeps a fit with
# fewer samples than coefficients (or clustered views) well posed without visibly biasing it.
RIDGE = 1e-8


def fit_sh_coefficients(view_dirs, values, degree: int) -> np.ndarray:
    """Least-squares SH coefficients c [(L+1)²] minimising Σ (y(v_i)ᵀ c - values_i)² (tiny ridge).

    ``view_dirs`` [N,3], ``values`` [N].
    """
    y = real_sh_basis(unit_directions(view_dirs, "view_dirs").reshape(-1, 3), degree)
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(values) != len(y):
        raise ValueError(f"fit_sh_coefficients: {len(y)} directions but {len(values)} values")
    gram = y.T @ y
    gram[np.diag_indices_from(gram)] += RIDGE * max(np.trace(gram) / len(gram), 1e-300)
    return np.linalg.solve(gram, y.T @ values)


class StaticSH(SHRewardMap):
    """One SH coefficient vector [(L+1)²], the same for every Sun direction (``eclipse_gate``: see
    :class:`SHRewardMap`)."""

    def __init__(self, coefficients: np.ndarray, degree: int, eclipse_gate: float | None = None):
        self.degree = int(degree)
        self.coeffs = np.asarray(coefficients, dtype=np.float64)
        self.eclipse_gate = eclipse_gate

    @classmethod
    def fit(cls, sun_dirs, view_dirs, rewards, degree: int, eclipse_gate: float | None = None) -> "StaticSH":
        """Fit to the samples ([N,3], [N,3], [N]); the Sun direction only decides the eclipse gate."""
        s, v, r = training_samples(sun_dirs, view_dirs, rewards, eclipse_gate)
        return cls(fit_sh_coefficients(v, r, degree), degree, eclipse_gate)

    def _coefficients(self, sun_unit: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.coeffs, sun_unit.shape[:-1] + self.coeffs.shape).copy()


class InterpolatedSH(SHRewardMap):
    """Per-context SH fits [K,(L+1)²] at Sun directions [K,3], interpolated in Sun direction.

    ``mode="nearest"`` takes the context with the smallest Sun angle; ``mode="linear"`` blends the
    two nearest contexts with weights inversely proportional to their Sun angles (linear in angle
    along the arc between two neighbouring contexts; exact at a context).
    """

    MODES = ("nearest", "linear")

    def __init__(
        self, sun_dirs: np.ndarray, coefficients: np.ndarray, degree: int, mode: str = "linear",
        eclipse_gate: float | None = None,
    ):  # fmt: skip
        if mode not in self.MODES:
            raise ValueError(f"InterpolatedSH: mode must be one of {self.MODES}, got {mode!r}")
        self.sun = unit_directions(sun_dirs, "sun_dirs").reshape(-1, 3)
        self.coeffs = np.asarray(coefficients, dtype=np.float64)
        if self.coeffs.shape[0] != len(self.sun):
            raise ValueError(f"InterpolatedSH: {len(self.sun)} Sun directions but {self.coeffs.shape[0]} fits")
        if mode == "linear" and len(self.sun) < 2:
            raise ValueError("InterpolatedSH: linear interpolation needs at least 2 contexts")
        self.degree = int(degree)
        self.mode = mode
        self.eclipse_gate = eclipse_gate

    @classmethod
    def fit(
        cls, sun_dirs, view_dirs, rewards, degree: int, mode: str = "linear", eclipse_gate: float | None = None
    ) -> "InterpolatedSH":
        """One fit per distinct Sun direction among the samples ([N,3], [N,3], [N]); with a gate,
        only the lit contexts are fit and interpolated."""
        s, v, r = training_samples(sun_dirs, view_dirs, rewards, eclipse_gate)
        suns, inverse = np.unique(s, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        coeffs = np.stack([fit_sh_coefficients(v[inverse == k], r[inverse == k], degree) for k in range(len(suns))])
        return cls(suns, coeffs, degree, mode, eclipse_gate)

    def _coefficients(self, s: np.ndarray) -> np.ndarray:
        angle = np.arccos(np.clip(s @ self.sun.T, -1.0, 1.0))  # [..., K]
        if self.mode == "nearest":
            return self.coeffs[np.argmin(angle, axis=-1)]
        two = np.argsort(angle, axis=-1)[..., :2]
        a = np.take_along_axis(angle, two, axis=-1)
        total = a.sum(-1, keepdims=True)
        # w_0 = a_1 / (a_0 + a_1): the nearer context weighs more; on a context, its fit alone.
        w = np.where(total > 0, a[..., ::-1] / np.where(total > 0, total, 1.0), [1.0, 0.0])
        return np.einsum("...k,...kc->...c", w, self.coeffs[two])
