"""Image error measures shared by GS training, evaluation and the PSNR grid (eq. 9)."""

from __future__ import annotations

import math

import numpy as np

# MSE floor: identical images would give PSNR = +inf, which CSV and the mean per context cannot
# hold; 1e-10 caps PSNR at 100 dB, far above any reward bound, so the reward is unaffected.
MSE_FLOOR = 1e-10


def psnr(pred, target) -> float:
    """PSNR [dB] of eq. (9), 10·log10(1 / MSE), for images with values normalised to [0, 1].

    ``pred`` and ``target`` are arrays of equal shape (e.g. [H,W,3]); the MSE runs over all
    entries, background included. MSE is floored at :data:`MSE_FLOOR` (PSNR ≤ 100 dB).
    """
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if pred.shape != target.shape:
        raise ValueError(f"psnr: image shapes differ, pred {pred.shape} vs target {target.shape}")
    mse = float(np.mean((pred - target) ** 2))
    if not np.isfinite(mse):
        raise ValueError("psnr: images contain non-finite values")
    return float(10.0 * np.log10(1.0 / max(mse, MSE_FLOOR)))


def psnr_from_mse(mse, scalar: bool = False) -> np.ndarray | float:
    """PSNR [dB] of mean squared error(s) ``mse`` (scalar or array), with the :data:`MSE_FLOOR`.

    ``scalar``: ``mse`` is one Python number and the result a Python float computed with
    ``math.log10`` (the C math library's), as GS training's running ``psnr_train`` has always
    been; numpy's log10 (its own SIMD code on some CPUs) may differ from it in the last bit."""
    if scalar:
        return 10 * math.log10(1 / max(mse, MSE_FLOOR))
    return 10.0 * np.log10(1.0 / np.maximum(np.asarray(mse, dtype=np.float64), MSE_FLOOR))
