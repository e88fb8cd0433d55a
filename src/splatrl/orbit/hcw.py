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


def mean_motion(altitude_m: float = 400e3, mu: float = MU_EARTH) -> float:
    """Mean motion n [rad/s] of a circular orbit at ``altitude_m`` [m]."""
    r = orbit_radius(altitude_m)
    return float(np.sqrt(mu / r**3))


def stm(n: float, dt: float) -> np.ndarray:
    """Closed-form HCW state-transition matrix Φ(dt) (6x6) for state [x, y, z, vx, vy, vz].

    ``n`` is the mean motion [rad/s], ``dt`` the propagation time [s] (any sign).
    """
    nt = n * dt
    c, s = np.cos(nt), np.sin(nt)
    return np.array(
        [
            [4.0 - 3.0 * c, 0.0, 0.0, s / n, 2.0 * (1.0 - c) / n, 0.0],
            [6.0 * (s - nt), 1.0, 0.0, -2.0 * (1.0 - c) / n, (4.0 * s - 3.0 * nt) / n, 0.0],
            [0.0, 0.0, c, 0.0, 0.0, s / n],
            [3.0 * n * s, 0.0, 0.0, c, 2.0 * s, 0.0],
            [-6.0 * n * (1.0 - c), 0.0, 0.0, -2.0 * s, 4.0 * c - 3.0, 0.0],
            [0.0, 0.0, -n * s, 0.0, 0.0, c],
        ]
    )


def propagate(state: np.ndarray, dt, n: float) -> np.ndarray:
    """Propagate HCW state(s) ``state`` [..., 6] by ``dt`` [s] (scalar, or [...] per state).

    Returns an array of the same shape. Vectorised: a batch of states with one ``dt`` uses one
    matrix product; per-state ``dt`` builds one STM per state.
    """
    state = np.asarray(state, dtype=np.float64)
    dt = np.asarray(dt, dtype=np.float64)
    if dt.ndim == 0:
        return state @ stm(n, float(dt)).T
    phis = np.stack([stm(n, float(t)) for t in dt.reshape(-1)]).reshape(dt.shape + (6, 6))
    return np.einsum("...ij,...j->...i", phis, state)
