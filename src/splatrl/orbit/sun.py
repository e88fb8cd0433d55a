"""Sun direction in the target body (LVLH) frame and cylindrical Earth shadow.

The Sun is fixed in the inertial frame at in-plane longitude ``sun_longitude`` and elevation
``sun_elevation`` (beta angle) above the orbital plane. With true anomaly ν measured from the
inertial X axis, the LVLH axes are x̂ = [cos ν, sin ν, 0], ŷ = [-sin ν, cos ν, 0], ẑ = [0, 0, 1],
so the body-frame Sun direction is

    s_body(ν) = [cos β cos(ν - λ), -cos β sin(ν - λ), sin β].

At ν = λ the Sun is at the target's zenith (+x); eclipse is centred on ν = λ + π.
"""

from __future__ import annotations

import numpy as np

from splatrl.orbit.hcw import R_EARTH, orbit_radius


def sun_direction_body(true_anomaly, sun_longitude: float, sun_elevation: float) -> np.ndarray:
    """Unit Sun direction(s) in the body frame, shape [..., 3], for true anomaly [rad] (scalar or
    array); the angles [rad] are the ``orbit`` section's (:attr:`splatrl.orbit.OrbitConfig.sun_longitude`, ...)."""
    nu = np.asarray(true_anomaly, dtype=np.float64)
    d = nu - sun_longitude
    cb = np.cos(sun_elevation)
    return np.stack([cb * np.cos(d), -cb * np.sin(d), np.full_like(d, np.sin(sun_elevation))], axis=-1)


def in_eclipse(true_anomaly, altitude_m: float, sun_longitude: float, sun_elevation: float):
    """True where the target lies in the cylindrical Earth shadow (bool, same shape as ``true_anomaly``).

    The target is shadowed when it is on the anti-Sun side (r·ŝ < 0) and its distance from the
    Sun–Earth line is below the Earth radius.
    """
    s = sun_direction_body(true_anomaly, sun_longitude, sun_elevation)
    # In the body frame the target's inertial position is r = R x̂, i.e. [R, 0, 0].
    r = orbit_radius(altitude_m)
    along = r * s[..., 0]
    perp2 = r * r - along * along
    return (along < 0.0) & (perp2 < R_EARTH * R_EARTH)


def eclipse_half_angle(altitude_m: float, sun_elevation: float) -> float:
    """Half-width [rad] of the eclipse arc in true anomaly, centred on the anti-Sun point (0 if none)."""
    r = orbit_radius(altitude_m)
    # Shadowed when r^2 (1 - cos^2 β cos^2 d') < R_E^2 with d' the angle from anti-Sun longitude.
    k = (1.0 - (R_EARTH / r) ** 2) / np.cos(sun_elevation) ** 2
    if k >= 1.0:
        return 0.0
    return float(np.arccos(np.sqrt(k)))


def eclipse_fraction(altitude_m: float, sun_elevation: float) -> float:
    """Fraction of a circular orbit spent in the cylindrical shadow (≈0.39 at 400 km, Sun in plane)."""
    return 2.0 * eclipse_half_angle(altitude_m, sun_elevation) / (2.0 * np.pi)


def eclipse_intervals(altitude_m: float, sun_longitude: float, sun_elevation: float):
    """(entry, exit) true anomalies [rad] of the shadow arc, in [0, 2π) for entry; None if no eclipse."""
    h = eclipse_half_angle(altitude_m, sun_elevation)
    if h == 0.0:
        return None
    centre = sun_longitude + np.pi
    return float(np.mod(centre - h, 2 * np.pi)), float(np.mod(centre - h, 2 * np.pi) + 2 * h)
