"""The ``sweep`` config section: the seeds of a sweep and the settings of its statistics."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from splatrl.config import Section


@dataclass(frozen=True)
class SweepConfig(Section):
    """Seed sweep (``splatrl.pipeline.plan`` adds the experiment once per seed) and its statistics
    (:mod:`splatrl.stats.seeds`). Defaults are ``config/config.yaml``'s: no sweep."""

    section: ClassVar[str] = "sweep"

    seeds: tuple[int, ...] = ()
    """Master seeds of the sweep, each a whole experiment; empty: no sweep (``config/sweep.yaml``
    lists 0..4)."""
    bootstrap_reps: int = 2000
    """Bootstrap resamples per confidence interval."""
    confidence: float = 0.95
    """Confidence level of the bootstrap intervals (percentile method, as rliable's default)."""
    bootstrap_seed: int = 0
    """Seed of the bootstrap resampling (the same intervals on every rerun)."""
    significance: float = 0.05
    """Level the summary's sentences compare the Wilcoxon p-values with."""
