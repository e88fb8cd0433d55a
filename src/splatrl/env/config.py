"""Typed configuration of the inspection environments (config sections ``env`` and ``coverage``;
``orbit`` is :class:`splatrl.orbit.OrbitConfig`).

The values come from the config (the paper's are noted on each field); ``from_dict`` builds one
from a YAML section and rejects unknown and missing keys by name, and construction validates every
value against the config schema and the value rules of :mod:`splatrl.config`
(:class:`splatrl.config.ConfigError`, a ValueError, names the key).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from splatrl.config import Section
from splatrl.orbit.config import OrbitConfig

__all__ = ["CoverageConfig", "EnvConfig", "OrbitConfig"]


@dataclass(frozen=True)
class EnvConfig(Section):
    """Inspection sMDP parameters (config section ``env``), shared by both environments."""

    section: ClassVar[str] = "env"

    r_collision_m: float
    """Collision radius r_coll [m], > 0: range ≤ r_coll terminates, captures need range > r_coll. Paper: 1."""
    r_inspect_m: float
    """Inspection radius r_insp [m], > r_collision_m: captures need range ≤ r_insp (eq. 15). Paper: 250.
    Also the position scale of the observation."""
    r_keepin_m: float
    """Keep-in radius [m], > r_inspect_m: range > r_keepin terminates the episode. Paper: 1000."""
    init_r_min_m: float
    """Inner radius of the initial-position shell [m], in (r_collision_m, init_r_max_m]. Paper: 8."""
    init_r_max_m: float
    """Outer radius of the initial-position shell [m], ≤ r_keepin_m; positions are uniform in the
    shell's volume. Paper: 250."""
    init_velocity: str
    """Mean initial relative velocity: "drift_free" = [0, -2 n x0, 0], the HCW condition without
    secular along-track drift (the unforced chaser stays on a bounded relative orbit), or "rest" =
    zero relative velocity. The paper does not publish its distribution."""
    init_velocity_sigma_mps: float
    """Per-axis standard deviation [m/s], ≥ 0, of isotropic Gaussian noise added to the mean
    initial velocity. Project choice (the paper gives none)."""
    dv_max_mps: float
    """Maximum impulsive Δv norm per decision [m/s], > 0. The action's first three components
    map to Δv = dv_max · a / max(1, ‖a‖). Paper: 0.1."""
    tau_min_s: float
    """Shortest coast [s], > 0; u_τ = -1 maps to it. Paper: 10."""
    tau_max_s: float
    """Longest coast [s], ≥ tau_min_s; u_τ = +1 maps to it (linear in between). Paper: 300."""
    capture_threshold: float
    """A capture is requested when u_cap > capture_threshold, in [-1, 1). Paper: "decision threshold" (0)."""
    novelty_deg: float
    """A capture is novel when its view direction is ≥ this angle [deg] from every earlier
    successful capture of the episode, in [0, 180]. Paper: 10."""
    budget: int
    """Successful (valid and novel) captures per episode, ≥ 1; reaching it terminates. Paper: 31."""
    max_orbits: float
    """Episode duration limit in target orbital periods, > 0; reaching it truncates. Paper: 10."""
    collision_penalty: float
    """Reward subtracted when an episode ends by collision, ≥ 0. Not given in the paper; the same in both envs."""
    escape_penalty: float
    """Reward subtracted when the chaser leaves the keep-in sphere, ≥ 0. Not given in the paper."""
    coast_check_dt_s: float
    """Spacing [s], ≥ 0, of the samples inside each coast at which collision and keep-in are also
    checked (0: only at decisions). Project choice: a 300 s coast can pass through the 1 m sphere
    between decisions; the paper does not say how it checks."""
    sun_table_size: int
    """Samples of the reward model's coefficients ĉ(s(ν)) tabulated over one orbit of true anomaly,
    ≥ 16; the observation uses the nearest sample (0.1° spacing by default). Project choice:
    evaluating the MLP every step would dominate the step time."""

@dataclass(frozen=True)
class CoverageConfig(Section):
    """Coverage-baseline waypoint rule (config section ``coverage``), after Stephenson et al. / bsk_rl."""

    section: ClassVar[str] = "coverage"

    n_waypoints: int
    """Fibonacci waypoints on the unit sphere with outward normals, ≥ 1. Paper/bsk_rl: 100."""
    view_angle_deg: float
    """A waypoint is seen when the view direction is within this angle [deg] of its normal, in (0, 180]. bsk_rl: 30."""
    sun_angle_deg: float
    """...and the Sun is within this angle [deg] of its normal, in (0, 180]. Paper: 60."""
