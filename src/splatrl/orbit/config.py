"""Typed ``orbit`` config section: the target's circular orbit and the inertially fixed Sun."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from splatrl.config import Section


@dataclass(frozen=True)
class OrbitConfig(Section):
    """Target orbit and Sun geometry (config section ``orbit``)."""

    section: ClassVar[str] = "orbit"

    altitude_m: float
    """Circular-orbit altitude above the equatorial radius [m], > 0. Paper: 400 km."""
    sun_longitude_deg: float
    """Inertial in-plane Sun longitude [deg], measured like the true anomaly; the Sun is at the
    target's zenith when the true anomaly equals it. Any finite value. Paper: Sun in the orbital plane."""
    sun_elevation_deg: float
    """Sun elevation above the orbital plane (beta angle) [deg], in [-90, 90]. Paper: 0 (in plane)."""

    @property
    def sun_longitude(self) -> float:
        """Sun longitude [rad]."""
        return math.radians(self.sun_longitude_deg)

    @property
    def sun_elevation(self) -> float:
        """Sun elevation [rad]."""
        return math.radians(self.sun_elevation_deg)
