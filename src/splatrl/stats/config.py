"""The ``sweep`` config section: the seeds of a sweep and the settings of its statistics."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from splatrl.config import Section


@dataclass(frozen=True)
class SweepConfig(Section):
    """Seed sweep (``splatrl.pipeline.plan`` adds the experiment once per seed) and its statistics
    (:mod:`splatrl.stats.seeds`); ``config/config.yaml`` runs no sweep."""

    section: ClassVar[str] = "sweep"

    seeds: tuple[int, ...]
    """Master seeds of the sweep, each a whole experiment; empty: no sweep (``config/sweep.yaml``
    lists 0..9 at the default scale, ``config/quick.yaml`` 0..4 at a reduced one)."""
    bootstrap_reps: int
    """Bootstrap resamples per confidence interval."""
    confidence: float
    """Confidence level of the bootstrap intervals (percentile method, as rliable's default)."""
    bootstrap_seed: int
    """Seed of the bootstrap resampling (the same intervals on every rerun)."""
    significance: float
    """Level the summary's sentences compare the paired t-test p-values with."""
    primary_metric: str
    """The metric each paired comparison is decided on (the paper's lead column, Chamfer ÷ D);
    the other metrics are secondary, their p-values Holm-adjusted within the comparison."""


@dataclass(frozen=True)
class MechanismConfig:
    """How the geometric mechanism number (:mod:`splatrl.stats.mechanism`) is sampled: the
    ``sensitivity.mechanism`` mapping (checked by the schema with the whole config)."""

    n_contexts: int
    """Sun positions over the orbit (equal true-anomaly steps; eclipse ones left out)."""
    n_views: int
    """Fibonacci view directions per Sun position, at the dataset's camera range."""
    image_size: int
    """Ray-traced image size [px] of each (view, Sun) pair."""
    wing_lit_min: float
    """A pair sees the withheld wing lit when its sunlit wing pixels are at least this share of the
    target's pixels."""

