"""Real spherical-harmonic basis, the paper's eq. (4).

The complex harmonics of eq. (3) carry the Condon–Shortley phase in P_ℓ^m; the (-1)^m of eq. (4)
cancels it, so the real basis is the usual one of graphics and geodesy:
Y_{1,-1} = c·y, Y_{1,0} = c·z, Y_{1,1} = c·x with c = sqrt(3 / 4π). Order: ℓ = 0..L and, within
ℓ, m = -ℓ..ℓ, so index(ℓ, m) = ℓ² + ℓ + m. Orthonormal over the unit sphere (∫ Y_i Y_j dΩ = δ_ij).

The polar angle θ is measured from +z and the azimuth φ from +x towards +y. The basis is
evaluated as polynomials in the Cartesian components (sin^m θ e^{imφ} = (x + iy)^m for unit
vectors), so there is no atan2 and no pole singularity, and the torch path is differentiable
everywhere.
"""

from __future__ import annotations

import functools
import math

import numpy as np

try:  # torch is a project dependency, but the numpy path must not need it at import time.
    import torch
except ImportError:  # pragma: no cover - torch is installed in every supported environment
    torch = None


def n_basis(degree: int) -> int:
    """Number of real SH functions through ``degree``: (degree + 1)²."""
    return (int(degree) + 1) ** 2


def sh_index(l: int, m: int) -> int:
    """Column of Y_{ℓm} in :func:`real_sh_basis` output (ℓ ≥ 0, |m| ≤ ℓ)."""
    if l < 0 or abs(m) > l:
        raise ValueError(f"invalid SH index (l={l}, m={m}): need l >= 0 and |m| <= l")
    return l * l + l + m


def _normalisation(l: int, m: int) -> float:
    """N_{ℓ|m|} = sqrt((2ℓ+1)/(4π) · (ℓ-|m|)!/(ℓ+|m|)!), times sqrt(2) for m ≠ 0 (eq. 4)."""
    am = abs(m)
    k = math.sqrt((2 * l + 1) / (4.0 * math.pi) * math.factorial(l - am) / math.factorial(l + am))
    return k * math.sqrt(2.0) if m != 0 else k


def _unit_xyz(dirs, degree):
    """Validate ``degree`` and ``dirs`` [..., 3]; return (unit dirs, is_torch, stack function)."""
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 0:
        raise ValueError(f"degree must be a non-negative integer, got {degree!r}")
    is_torch = torch is not None and isinstance(dirs, torch.Tensor)
    if not is_torch:
        dirs = np.asarray(dirs)
        if not np.issubdtype(dirs.dtype, np.floating):
            dirs = dirs.astype(np.float64)
    if dirs.shape[-1:] != (3,):
        raise ValueError(f"dirs must have shape [..., 3], got {tuple(dirs.shape)}")
    if is_torch:
        if not dirs.is_floating_point():
            dirs = dirs.to(torch.get_default_dtype())
        norm = torch.linalg.vector_norm(dirs, dim=-1, keepdim=True)
        bad = ~(torch.isfinite(norm) & (norm > 0))
        n_bad = int(bad.sum())
    else:
        norm = np.sqrt(np.einsum("...i,...i->...", dirs, dirs))[..., None]
        # NaN fails both comparisons, inf the second: one pass finds every bad direction.
        n_bad = 0 if np.all((norm > 0) & (norm < np.inf)) else int(np.count_nonzero(~((norm > 0) & (norm < np.inf))))
    if n_bad:
        raise ValueError(f"dirs contains {n_bad} zero-length or non-finite direction(s)")
    return dirs / norm, is_torch, (torch.stack if is_torch else np.stack)


def real_sh_basis_recurrence(dirs, degree: int):
    """Eq. (4) by the associated-Legendre recurrence: the obviously-correct form.

    Same arguments, result and errors as :func:`real_sh_basis`, which uses it for torch input
    (elementwise ops whose backward is cheap: 3x faster than the monomial gathers for 20k
    directions) and checks its numpy monomial form (:func:`_monomial_form`) against it.
    """
    unit, _, stack = _unit_xyz(dirs, degree)
    degree = int(degree)
    x, y, z = unit[..., 0], unit[..., 1], unit[..., 2]

    # C_m + i S_m = (x + i y)^m = sin^m θ e^{imφ}.
    cos_m, sin_m = [x * 0 + 1], [x * 0]
    for _ in range(degree):
        c, s = cos_m[-1], sin_m[-1]
        cos_m.append(x * c - y * s)
        sin_m.append(x * s + y * c)

    # Q_ℓ^m(z) = P_ℓ^m(z) / sin^m θ without the Condon–Shortley phase (eq. 4's (-1)^m removes it),
    # a polynomial in z by the standard three-term recurrence in ℓ at fixed m.
    out = [None] * n_basis(degree)
    for m in range(degree + 1):
        q_prev = None
        q = x * 0 + float(math.prod(range(1, 2 * m, 2)))  # (2m-1)!!
        for l in range(m, degree + 1):
            if l == m + 1:
                q_prev, q = q, (2 * m + 1) * z * q
            elif l > m + 1:
                q_prev, q = q, ((2 * l - 1) * z * q - (l + m - 1) * q_prev) / (l - m)
            if m == 0:
                out[sh_index(l, 0)] = _normalisation(l, 0) * q
            else:
                k = _normalisation(l, m)
                out[sh_index(l, m)] = k * q * cos_m[m]
                out[sh_index(l, -m)] = k * q * sin_m[m]
    return stack(out, -1)


@functools.lru_cache(maxsize=None)
def _monomial_form(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Exponents [(L+1)², 3] and matrix C [(L+1)², (L+1)²] with Y(v) = C · (x^a y^b z^c)_k on the sphere.

    On the unit sphere z² = 1 - x² - y², so the monomials x^a y^b z^c with c ∈ {0, 1} and
    a + b + c ≤ L span exactly the polynomials of degree ≤ L there: (L+1)(L+2)/2 + L(L+1)/2 =
    (L+1)² of them, one per SH function. C follows from the reference basis by least squares at
    well-spread directions (exact up to rounding; the fit residual is checked).
    """
    exps = np.array(
        [(a, d - c - a, c) for c in (0, 1) for d in range(c, degree + 1) for a in range(d - c + 1)], dtype=np.intp
    )
    n = n_basis(degree)
    # Fibonacci lattice, 4x oversampled: well conditioned for the degrees used here.
    i = np.arange(4 * n) + 0.5
    zz = 1.0 - 2.0 * i / (4 * n)
    rr = np.sqrt(1.0 - zz * zz)
    ph = np.pi * (3.0 - np.sqrt(5.0)) * i
    pts = np.stack([rr * np.cos(ph), rr * np.sin(ph), zz], axis=-1)
    mono = np.prod(pts[:, None, :] ** exps[None, :, :], axis=-1)
    ref = real_sh_basis_recurrence(pts, degree)
    coef, *_ = np.linalg.lstsq(mono, ref, rcond=None)
    residual = np.abs(mono @ coef - ref).max()
    if residual > 1e-9:  # pragma: no cover - would mean the monomial set does not span
        raise RuntimeError(f"SH monomial form of degree {degree} is inaccurate (residual {residual:.2e})")
    return exps, np.ascontiguousarray(coef.T)


def real_sh_basis(dirs, degree: int):
    """Evaluate the real SH basis of eq. (4) through ``degree`` at directions ``dirs``.

    Args:
        dirs: directions, shape [..., 3] (numpy array or torch tensor); normalised here, so any
            non-zero length works. Body-frame Cartesian components (x, y, z).
        degree: maximum degree L ≥ 0 (the paper uses 4).

    Returns:
        Basis values, shape [..., (L+1)²], same library and floating dtype as ``dirs``
        (integer numpy input gives float64). Columns ordered ℓ = 0..L, m = -ℓ..ℓ. The torch path is
        differentiable with respect to ``dirs``.

    Raises:
        ValueError: if ``degree`` is not a non-negative integer, the last axis is not 3, or a
            direction has zero or non-finite length.

    numpy input is evaluated as a fixed matrix times monomials x^a y^b z^c (:func:`_monomial_form`):
    about a dozen array operations whatever the degree, so a single env-step query costs little.
    torch input goes through :func:`real_sh_basis_recurrence` (faster under autograd).
    """
    if torch is not None and isinstance(dirs, torch.Tensor):
        return real_sh_basis_recurrence(dirs, degree)
    unit, _, _ = _unit_xyz(dirs, degree)
    degree = int(degree)
    exps, coef = _monomial_form(degree)
    powers = unit[..., :, None] ** np.arange(degree + 1, dtype=unit.dtype)  # [..., 3, L+1]
    mono = powers[..., 0, exps[:, 0]] * powers[..., 1, exps[:, 1]] * powers[..., 2, exps[:, 2]]
    return mono @ coef.T.astype(mono.dtype, copy=False)
