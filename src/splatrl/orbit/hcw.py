"""Hill–Clohessy–Wiltshire relative dynamics for a circular target orbit.

Equations of motion (x radial, y along-track, z orbit normal, mean motion n):

    x'' - 2 n y' - 3 n^2 x = 0,    y'' + 2 n x' = 0,    z'' + n^2 z = 0.
"""

from __future__ import annotations

import numpy as np

MU_EARTH = 3.986004418e14  # m^3 s^-2, WGS-84 / EGM-96 gravitational parameter
R_EARTH = 6378137.0  # m, WGS-84 equatorial radius


def orbit_radius(altitude_m: float) -> float:
    """Radius of a circular orbit [m] at ``altitude_m`` above the equatorial radius."""
    return R_EARTH + float(altitude_m)


def mean_motion(altitude_m: float, mu: float = MU_EARTH) -> float:
    """Mean motion n [rad/s] of a circular orbit at ``altitude_m`` [m]."""
    r = orbit_radius(altitude_m)
    return float(np.sqrt(mu / r**3))


def stm_modes(n: float) -> np.ndarray:
    """Constant matrices B [4, 6, 6] with Φ(dt) = B0 + cos(n dt) B1 + sin(n dt) B2 + n dt B3.

    Every HCW solution is a constant, an orbital-rate oscillation and a secular along-track drift;
    this split lets callers evaluate Φ at many times, or Φ(dt) x0 for one state at many times, with a
    [..., 4] trig basis times one fixed matrix. ``n`` is the mean motion [rad/s], > 0.
    """
    if not n > 0.0:
        raise ValueError(f"mean motion n must be > 0 rad/s, got {n!r}")
    b = np.zeros((4, 6, 6))
    b0, b1, b2, b3 = b
    b0[0, 0], b1[0, 0] = 4.0, -3.0  # x
    b2[0, 3] = 1.0 / n
    b0[0, 4], b1[0, 4] = 2.0 / n, -2.0 / n
    b2[1, 0], b3[1, 0] = 6.0, -6.0  # y
    b0[1, 1] = 1.0
    b0[1, 3], b1[1, 3] = -2.0 / n, 2.0 / n
    b2[1, 4], b3[1, 4] = 4.0 / n, -3.0 / n
    b1[2, 2] = 1.0  # z
    b2[2, 5] = 1.0 / n
    b2[3, 0] = 3.0 * n  # vx
    b1[3, 3] = 1.0
    b2[3, 4] = 2.0
    b0[4, 0], b1[4, 0] = -6.0 * n, 6.0 * n  # vy
    b2[4, 3] = -2.0
    b0[4, 4], b1[4, 4] = -3.0, 4.0
    b2[5, 2] = -n  # vz
    b1[5, 5] = 1.0
    return b


def stm_basis(n: float, dt) -> np.ndarray:
    """Trig basis [1, cos(n dt), sin(n dt), n dt], shape dt.shape + (4,), that weights :func:`stm_modes`."""
    nt = n * np.asarray(dt, dtype=np.float64)
    return np.stack([np.ones_like(nt), np.cos(nt), np.sin(nt), nt], axis=-1)


def stm(n: float, dt) -> np.ndarray:
    """Closed-form HCW state-transition matrix Φ(dt) for state [x, y, z, vx, vy, vz].

    ``n`` is the mean motion [rad/s] (> 0), ``dt`` the propagation time [s] (any sign), a scalar
    or an array of any shape. Returns shape (6, 6) for scalar ``dt`` and ``dt.shape + (6, 6)``
    otherwise (vectorised over ``dt``, no Python loop).
    """
    basis = stm_basis(n, dt)
    return (basis @ stm_modes(n).reshape(4, 36)).reshape(basis.shape[:-1] + (6, 6))


def propagate(state: np.ndarray, dt, n: float) -> np.ndarray:
    """Propagate HCW state(s) ``state`` [..., 6] by ``dt`` [s] (scalar, or [...] per state).

    Returns an array of the same shape as ``state`` (broadcast against ``dt``). A single ``dt``
    uses one matrix product; per-state ``dt`` builds all STMs in one vectorised call.
    """
    state = np.asarray(state, dtype=np.float64)
    if state.shape[-1:] != (6,):
        raise ValueError(f"state must have shape [..., 6], got {state.shape}")
    dt = np.asarray(dt, dtype=np.float64)
    if dt.ndim == 0:
        return state @ stm(n, float(dt)).T
    return np.einsum("...ij,...j->...i", stm(n, dt), state)
