"""The ``sweep`` config section: the seeds of a sweep and the settings of its statistics."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import ClassVar

from splatrl.config import Section


@dataclass(frozen=True)
class SweepConfig(Section):
    """Seed sweep (``splatrl.pipeline.plan`` adds the experiment once per seed) and its statistics
    (:mod:`splatrl.stats.seeds`). Defaults are ``config/config.yaml``'s: no sweep."""

    section: ClassVar[str] = "sweep"

    seeds: tuple[int, ...] = ()
    """Master seeds of the sweep, each a whole experiment; empty: no sweep (``config/sweep.yaml``
    lists 0..9 at the default scale, ``config/quick.yaml`` 0..4 at a reduced one)."""
    bootstrap_reps: int = 2000
    """Bootstrap resamples per confidence interval."""
    confidence: float = 0.95
    """Confidence level of the bootstrap intervals (percentile method, as rliable's default)."""
    bootstrap_seed: int = 0
    """Seed of the bootstrap resampling (the same intervals on every rerun)."""
    significance: float = 0.05
    """Level the summary's sentences compare the paired t-test p-values with."""
    primary_metric: str = "chamfer"
    """The metric each paired comparison is decided on (the paper's lead column, Chamfer ÷ D);
    the other metrics are secondary, their p-values Holm-adjusted within the comparison."""


@dataclass(frozen=True)
class MechanismConfig:
    """How the geometric mechanism number (:mod:`splatrl.stats.mechanism`) is sampled: the
    ``sensitivity.mechanism`` mapping (checked by the schema with the whole config)."""

    n_contexts: int = 24
    """Sun positions over the orbit (equal true-anomaly steps; eclipse ones left out)."""
    n_views: int = 300
    """Fibonacci view directions per Sun position, at the dataset's camera range."""
    image_size: int = 64
    """Ray-traced image size [px] of each (view, Sun) pair."""
    wing_lit_min: float = 0.05
    """A pair sees the withheld wing lit when its sunlit wing pixels are at least this share of the
    target's pixels."""


@dataclass(frozen=True)
class SensitivityConfig(Section):
    """One-factor-at-a-time sensitivity study (``splatrl.pipeline.plan`` adds, per setting, the
    experiment at each of ``seeds`` and the setting's mechanism number; stage
    ``sensitivity_summary`` compares them). ``settings`` maps a name to a config overlay (nested
    dict merged onto the base config); ``run`` names the settings to run (None: all)."""

    section: ClassVar[str] = "sensitivity"

    seeds: tuple[int, ...] = ()
    """Seeds of every setting (each a whole experiment per setting)."""
    settings: dict = field(default_factory=dict)
    """Setting name -> config overlay (nested mapping), e.g. ``{"coverage": {"sun_angle_deg": 90}}``."""
    run: tuple[str, ...] | None = None
    """Settings to run (None: all of ``settings``)."""
    mechanism: dict = field(default_factory=lambda: dataclasses.asdict(MechanismConfig()))
    """:class:`MechanismConfig` as a mapping."""

    def selected(self) -> dict:
        """The settings to run, name -> overlay, in ``settings`` order."""
        names = list(self.settings) if self.run is None else list(self.run)
        return {n: self.settings[n] for n in names}
