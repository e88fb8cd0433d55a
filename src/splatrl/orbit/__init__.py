"""Orbital mechanics in the target's LVLH/Hill frame (x radial, y along-track, z orbit normal).

The target is nadir-locked, so its body frame is the LVLH frame; SI units throughout.
"""

from splatrl.orbit.config import OrbitConfig
from splatrl.orbit.hcw import MU_EARTH, R_EARTH, mean_motion, orbit_radius, propagate, stm, stm_basis, stm_modes
from splatrl.orbit.sun import (
    eclipse_fraction,
    eclipse_half_angle,
    eclipse_intervals,
    in_eclipse,
    sun_direction_body,
)

__all__ = [
    "OrbitConfig",
    "MU_EARTH",
    "R_EARTH",
    "mean_motion",
    "orbit_radius",
    "propagate",
    "stm",
    "stm_basis",
    "stm_modes",
    "sun_direction_body",
    "in_eclipse",
    "eclipse_fraction",
    "eclipse_half_angle",
    "eclipse_intervals",
]
