"""Typed ``orbit`` config section: the target's circular orbit and the inertially fixed Sun."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from splatrl.config import Section


# Range checks shared with splatrl.env.config (a candidate for splatrl.config).
def _check(cond: bool, name: str, value: Any, rule: str) -> None:
    """Raise ValueError naming ``name`` and ``value`` unless ``cond``."""
    if not cond:
        raise ValueError(f"{name} must be {rule}, got {value!r}")


def _finite(x: Any) -> bool:
    """True for a finite int or float (bool excluded)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class OrbitConfig(Section):
    """Target orbit and Sun geometry (config section ``orbit``)."""

    section: ClassVar[str] = "orbit"

    altitude_m: float = 400e3
    """Circular-orbit altitude above the equatorial radius [m], > 0. Paper: 400 km."""
    sun_longitude_deg: float = 0.0
    """Inertial in-plane Sun longitude [deg], measured like the true anomaly; the Sun is at the
    target's zenith when the true anomaly equals it. Any finite value. Paper: Sun in the orbital plane."""
    sun_elevation_deg: float = 0.0
    """Sun elevation above the orbital plane (beta angle) [deg], in [-90, 90]. Paper: 0 (in plane)."""

    def __post_init__(self) -> None:
        _check(_finite(self.altitude_m) and self.altitude_m > 0, "orbit.altitude_m", self.altitude_m, "> 0")
        _check(_finite(self.sun_longitude_deg), "orbit.sun_longitude_deg", self.sun_longitude_deg, "finite")
        _check(
            _finite(self.sun_elevation_deg) and -90 <= self.sun_elevation_deg <= 90,
            "orbit.sun_elevation_deg",
            self.sun_elevation_deg,
            "in [-90, 90]",
        )


    @property
    def sun_longitude(self) -> float:
        """Sun longitude [rad]."""
        return math.radians(self.sun_longitude_deg)

    @property
    def sun_elevation(self) -> float:
        """Sun elevation [rad]."""
        return math.radians(self.sun_elevation_deg)
