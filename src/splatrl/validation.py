"""The one check of a whole config: the schema, then every rule between values.

:data:`CROSS_RULES` is the single, explicit table of the rules between config values. Most need
nothing but the values and are defined in :mod:`splatrl.config` (:data:`splatrl.config.VALUE_RULES`,
which typed sections also check at construction); the rules below need the package's knowledge
(the target's geometry, the orbit's eclipses, the target's parts), which the config layer cannot
import, so they and the table live here, above every package they read. No rule is registered by
importing a module: :func:`validate` checks the same rules whatever was imported before.

:func:`validate` is what Snakemake (``workflow/rules/common.smk``) and the ``splatrl`` CLI run
before any job (they import it as ``splatrl.pipeline.validate``, the same function);
:func:`load_config` merges config files and validates the result.
"""

from __future__ import annotations

from splatrl.config import (
    ConfigError,
    CrossRule,
    VALUE_RULES,
    canonical,
    check_schema,
    cross_rule,
    merge_config,
)
from splatrl.design import METRICS
from splatrl.orbit import OrbitConfig
from splatrl.render.dataset import sun_contexts
from splatrl.target.spacecraft import LABEL_NAMES, TargetConfig, build_target


@cross_rule("dataset.camera_distance_m", "target")
def _camera_outside_target(distance, target):
    """dataset.camera_distance_m > the target's bounding radius (built from the target section)"""
    try:
        radius = build_target(TargetConfig.from_dict(target)).radius
    except ConfigError:
        return None  # the target section's own error is reported by its rules
    return f"must exceed the target's bounding radius {radius:.3f} m" if not distance > radius else None


@cross_rule("reward_model.val_contexts", "dataset.n_sun_contexts", "orbit")
def _lit_context_left_to_fit(val, n, orbit):
    """at least one lit Sun context (orbit geometry) is not in reward_model.val_contexts"""
    try:
        contexts = sun_contexts(n, OrbitConfig.from_dict(orbit))
    except ConfigError:
        return None  # the orbit section's own error is reported by the schema
    lit = [c["index"] for c in contexts if not c["eclipse"]]
    if lit and set(lit) <= set(val):
        return f"holds out every lit Sun context {lit}: the reward model would be fit to eclipse only"
    return None


@cross_rule("metrics.withheld_part")
def _withheld_part_is_a_part(part):
    """metrics.withheld_part is a part label of the target (splatrl.target.spacecraft.LABEL_NAMES)"""
    return f"is not a part of the target; parts: {', '.join(LABEL_NAMES)}" if part not in LABEL_NAMES else None


@cross_rule("sweep.primary_metric")
def _primary_metric_is_a_metric(metric):
    """sweep.primary_metric is a metric of Table 1 and the sweep (splatrl.design.METRICS)"""
    return f"is not a metric; metrics: {', '.join(METRICS)}" if metric not in METRICS else None


CROSS_RULES: tuple[CrossRule, ...] = (
    *VALUE_RULES,
    _camera_outside_target,
    _lit_context_left_to_fit,
    _withheld_part_is_a_part,
    _primary_metric_is_a_metric,
)
"""Every rule between config values, each once: what :func:`validate` checks after the schema."""


def validate(cfg: dict) -> None:
    """Validate a whole config: the schema (every required key, its type and range), then every
    rule of :data:`CROSS_RULES`. Raises ``ConfigError`` naming the dotted key and what is allowed
    or which rule it broke."""
    check_schema(cfg)
    for r in CROSS_RULES:
        r.apply(cfg)


def load_config(paths, overrides: dict | None = None) -> dict:
    """Load and merge config files in order (later files override earlier ones) and
    ``overrides``, :func:`validate` the result and return it in :func:`splatrl.config.canonical`
    form."""
    cfg = merge_config(paths, overrides)
    validate(cfg)
    return canonical(cfg)
