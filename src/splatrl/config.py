"""Configuration: YAML loading with Snakemake's merge semantics, the schema, typed sections.

Each configuration fact has one home:

* **Keys, types, ranges, allowed values** of single values, and **which keys are required**: the
  JSON schema (``schemas/config.schema.yaml``, also reachable as ``workflow/schemas/``). Its
  ``required`` lists are what :func:`check_schema` enforces (every key is required: no code holds a
  default), integers are integers (``150.0`` is not), numbers are finite.
* **Rules between values** (``gs.densify_from <= gs.densify_until``, the context range of
  ``reward_model.val_contexts``, ...): the one table ``splatrl.validation.CROSS_RULES``. The rules
  that need nothing but the config values are defined here (:data:`VALUE_RULES`, so that a typed
  section checks its own at construction); the few that need the package's knowledge (the
  target's geometry, the orbit's eclipses) are defined beside that table.
* **Values**: the config files (``config/config.yaml`` and its overlays). The typed sections have
  no defaults of their own: they are built from a loaded config (``GSConfig.from_config(cfg)``), and
  a library call without one takes ``config/config.yaml``'s values (:func:`default_config`,
  ``GSConfig.default(iterations=60)``).

The one check of a whole config is ``splatrl.validation.validate`` (the schema, then every cross
rule), which raises :class:`ConfigError` naming the dotted key and the allowed values or the broken
rule; ``splatrl.validation.load_config`` merges the files and runs it. This module, the lowest layer,
holds its parts: :func:`merge_config`, :func:`check_schema` and :data:`VALUE_RULES`. The typed
sections (:class:`Section` subclasses such as ``GSConfig``) carry no checks of their own:
constructing one validates its values against its schema section and the value rules that read
only that section. :func:`canonical` gives equal numbers one spelling (``20`` and ``20.0`` for a
number-typed key), so they hash to the same job key.

Adding a section: its ``properties`` and ``required`` in the schema, its values in
``config/config.yaml``, its rules between values in :data:`VALUE_RULES` (or, if they need the
package's knowledge, in ``splatrl.validation``), and (optionally) a dataclass
``class XConfig(Section)`` with ``section = "x"`` and one field per schema key, without defaults
(``tests/test_config.py`` checks they agree).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, ClassVar

import yaml

SCHEMA_PATH = Path(__file__).parent / "schemas" / "config.schema.yaml"
DEFAULT_CONFIG_PATH = Path(__file__).parent / "default_config.yaml"
"""The default config, whose values :func:`default_config` gives library calls and the ``splatrl``
CLI takes as its base: package data (in the repository a link to ``config/config.yaml``, the file
one edits; a wheel holds a copy), so an installed package needs no checkout."""


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type, out of range or breaks a rule."""


def deep_update(base: dict, new: dict) -> dict:
    """Recursively merge ``new`` into a copy of ``base`` (mappings merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for k, v in new.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_update(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_yaml(path: Path) -> dict:
    """Read one config file (a mapping at top level); ConfigError naming the file otherwise."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"config file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"config file {path} is not valid YAML: {e}") from e
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping at top level, got {type(data).__name__}")
    return data


def merge_config(paths, overrides: dict | None = None) -> dict:
    """Load and merge config files in order (later files override earlier ones), then
    ``overrides``; not validated (``splatrl.validation.load_config`` validates the result)."""
    cfg: dict = {}
    for p in paths:
        cfg = deep_update(cfg, load_yaml(p))
    if overrides:
        cfg = deep_update(cfg, overrides)
    return cfg


_DEFAULT_CACHE: dict = {}


def default_config() -> dict:
    """The default config (:data:`DEFAULT_CONFIG_PATH`: ``config/config.yaml``), schema-checked and :func:`canonical`:
    the values of a library call or test that has no config of its own (a fresh copy each call)."""
    path = DEFAULT_CONFIG_PATH
    if not path.exists():
        raise ConfigError(f"config file {path} does not exist (the default config is package data, a link to "
                          "the repository's config/config.yaml; reinstall the package or pass a loaded config)")
    mtime = path.stat().st_mtime_ns
    if _DEFAULT_CACHE.get("mtime") != mtime:
        cfg = load_yaml(path)
        check_schema(cfg)
        _DEFAULT_CACHE.clear()
        _DEFAULT_CACHE.update(mtime=mtime, cfg=canonical(cfg))
    return copy.deepcopy(_DEFAULT_CACHE["cfg"])


# --------------------------------------------------------------------------------------------------
# Schema: single values


_SCHEMA_CACHE: dict = {}


def schema() -> dict:
    """The config schema as written in :data:`SCHEMA_PATH` (cached until the file changes)."""
    mtime = SCHEMA_PATH.stat().st_mtime_ns
    if _SCHEMA_CACHE.get("mtime") != mtime:
        doc = yaml.safe_load(SCHEMA_PATH.read_text())
        _SCHEMA_CACHE.clear()
        _SCHEMA_CACHE.update(mtime=mtime, doc=doc, validators={})
    return _SCHEMA_CACHE["doc"]


def _validator(section: str | None):
    """A cached Draft-7 validator of the whole schema (``None``) or of one section, with strict
    integers (``150.0`` is not an integer) and finite numbers (no NaN/inf)."""
    import jsonschema

    doc = schema()
    cache = _SCHEMA_CACHE["validators"]
    if section not in cache:
        checker = jsonschema.Draft7Validator.TYPE_CHECKER.redefine_many(
            {
                "integer": lambda _, x: isinstance(x, int) and not isinstance(x, bool),
                "number": lambda _, x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
            }
        )
        cls = jsonschema.validators.extend(jsonschema.Draft7Validator, type_checker=checker)
        node = doc if section is None else {"definitions": doc.get("definitions", {}), **doc["properties"][section]}
        cache[section] = cls(node)
    return cache[section]


def _join(*parts) -> str:
    return ".".join(str(p) for p in parts if p not in (None, ""))


def _allowed(node: dict) -> str:
    """The allowed values of schema ``node`` in words (type, enum, bounds)."""
    doc = schema()
    while "$ref" in node:  # "#/definitions/name"
        node = doc["definitions"][node["$ref"].rsplit("/", 1)[-1]]
    if "enum" in node:
        return "one of " + ", ".join(repr(v) for v in node["enum"])
    t = node.get("type")
    words = " or ".join(t) if isinstance(t, list) else (t or "value")
    words = words.replace("number", "finite number")
    bounds = []
    for k, op in (("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="), ("exclusiveMaximum", "<")):
        if k in node:
            bounds.append(f"{op} {node[k]}")
    if node.get("type") == "array" and isinstance(node.get("items"), dict):
        words += f" of ({_allowed(node['items'])})"
    return words + (" " + " and ".join(bounds) if bounds else "")


def _message(error, prefix: str | None) -> tuple[str, str]:
    """(dotted key, message) of one jsonschema error."""
    path = _join(prefix, *error.absolute_path)
    if error.validator == "additionalProperties":
        props = error.schema.get("properties", {})
        extra = sorted(set(error.instance) - set(props))
        return _join(path, extra[0] if extra else None), (
            f"unknown key; valid keys{' of ' + repr(path) if path else ''}: {', '.join(props)}"
        )
    if error.validator == "required":
        missing = [k for k in error.validator_value if k not in error.instance]
        node = error.schema.get("properties", {}).get(missing[0], {}) if missing else {}
        kind = "section" if node.get("type") == "object" else "key"
        return _join(path, missing[0] if missing else None), (
            f"missing key (a required {kind}{': ' + _allowed(node) if kind == 'key' else ''}; "
            "config/config.yaml holds every key)"
        )
    if error.validator == "type":
        return path, f"{error.instance!r} is not of type {error.validator_value!r} (allowed: {_allowed(error.schema)})"
    return path, f"{error.message} (allowed: {_allowed(error.schema)})"


def _raise_first(errors, prefix: str | None) -> None:
    errors = sorted(errors, key=lambda e: (len(list(e.absolute_path)), [str(p) for p in e.absolute_path]))
    if errors:
        more = f" (and {len(errors) - 1} more problem(s))" if len(errors) > 1 else ""
        key, msg = _message(errors[0], prefix)
        raise ConfigError(f"config key '{key or '<top level>'}': {msg}{more}")


def _plain(x):
    """Tuples as lists (JSON arrays), recursively, for validation."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def check_schema(cfg: dict) -> None:
    """Check a whole config against the schema alone (every required key, its type and range);
    ``ConfigError`` naming the dotted key and what is allowed. Part of
    ``splatrl.validation.validate``, which also checks every rule between values."""
    _raise_first(_validator(None).iter_errors(_plain(cfg)), None)


def validate_section(section: str, values: dict) -> None:
    """Validate one section's values against its schema section and the rules of
    :data:`VALUE_RULES` that read only this section (how typed sections check themselves).
    A section the schema does not list is not checked here (the agreement test catches it)."""
    if section not in schema().get("properties", {}):
        return
    _raise_first(_validator(section).iter_errors(_plain(values)), section)
    for r in VALUE_RULES:
        if all(k.split(".")[0] == section and "." in k for k in r.keys):
            r.apply({section: values})


# --------------------------------------------------------------------------------------------------
# Rules between values (the whole table is splatrl.validation.CROSS_RULES)


@dataclass(frozen=True)
class CrossRule:
    """A rule between config values: ``check(*values)`` returns None or what is wrong.

    ``keys`` are dotted keys (or whole sections); the first is the key the error names.
    """

    keys: tuple[str, ...]
    check: Callable[..., str | None]
    doc: str

    def apply(self, cfg: dict) -> None:
        """Raise ConfigError naming ``keys[0]`` if the rule fails; skip when a key is absent
        (the schema reports missing keys)."""
        values = []
        for k in self.keys:
            cur = cfg
            for part in k.split("."):
                if not isinstance(cur, dict) or part not in cur:
                    return
                cur = cur[part]
            values.append(cur)
        problem = self.check(*values)
        if problem:
            raise ConfigError(f"config key '{self.keys[0]}': {values[0]!r} {problem} (rule: {self.doc})")


def cross_rule(*keys: str):
    """Make the decorated ``check(*values) -> str | None`` a :class:`CrossRule` between ``keys``
    (its docstring states the rule). It registers nothing: a rule counts once it is listed in
    :data:`VALUE_RULES` or ``splatrl.validation.CROSS_RULES``."""

    def make(fn) -> CrossRule:
        return CrossRule(tuple(keys), fn, (fn.__doc__ or fn.__name__).strip())

    return make


@cross_rule("target.panel_normal", "target.wing_axis")
def _axes_differ(normal, wing):
    """target.panel_normal != target.wing_axis"""
    return f"must differ from target.wing_axis ({wing!r})" if normal == wing else None


@cross_rule("target.span_m", "target.bus_diameter_m", "target.wing_gap_m")
def _span_holds_wings(span, bus, gap):
    """target.span_m > target.bus_diameter_m + 2 * target.wing_gap_m (room for wings outside the bus)"""
    if span <= bus + 2 * gap:
        return f"leaves no room for wings outside the bus (bus_diameter_m={bus}, wing_gap_m={gap})"
    return None


@cross_rule("gs.densify_from", "gs.densify_until")
def _densify_window(start, until):
    """gs.densify_from <= gs.densify_until (equal values switch densification off)"""
    return f"is after gs.densify_until ({until}): nothing would be densified" if start > until else None


@cross_rule("gs.max_gaussians", "gs.init_points")
def _cap_above_init(cap, init):
    """gs.max_gaussians >= gs.init_points"""
    return f"is below gs.init_points ({init}): the cap could not hold" if cap < init else None


@cross_rule("psnr_grid.psnr_low_db", "psnr_grid.psnr_high_db")
def _psnr_band(low, high):
    """psnr_grid.psnr_low_db < psnr_grid.psnr_high_db (reward 1 at low, 0 at high, eq. 10)"""
    return f"must be below psnr_grid.psnr_high_db ({high})" if not low < high else None


@cross_rule("geo_grid.error_low", "geo_grid.error_high")
def _geo_band(low, high):
    """geo_grid.error_low < geo_grid.error_high (reward 0 at low, 1 at high)"""
    return f"must be below geo_grid.error_high ({high})" if not low < high else None


@cross_rule("fisher_grid.reward_low_quantile", "fisher_grid.reward_high_quantile")
def _fisher_band(low, high):
    """fisher_grid.reward_low_quantile < fisher_grid.reward_high_quantile (reward 0 at low, 1 at high)"""
    return f"must be below fisher_grid.reward_high_quantile ({high})" if not low < high else None


@cross_rule("reward_model.val_contexts", "dataset.n_sun_contexts")
def _val_contexts_in_range(val, n):
    """every reward_model.val_contexts index in 0..dataset.n_sun_contexts-1, and one context left to train"""
    bad = [i for i in val if not 0 <= i < n]
    if bad:
        return f"holds {bad}, outside the Sun contexts 0..{n - 1} (dataset.n_sun_contexts={n})"
    if len(set(val)) >= n:
        return f"holds out all {n} Sun contexts (dataset.n_sun_contexts): none left to fit"
    return None


@cross_rule("env.r_inspect_m", "env.r_collision_m")
def _inspect_beyond_collision(r_insp, r_coll):
    """env.r_inspect_m > env.r_collision_m"""
    return f"must exceed env.r_collision_m ({r_coll})" if not r_insp > r_coll else None


@cross_rule("env.r_keepin_m", "env.r_inspect_m")
def _keepin_beyond_inspect(r_keep, r_insp):
    """env.r_keepin_m > env.r_inspect_m"""
    return f"must exceed env.r_inspect_m ({r_insp})" if not r_keep > r_insp else None


@cross_rule("env.init_r_max_m", "env.r_keepin_m")
def _init_inside_keepin(r_max, r_keep):
    """env.init_r_max_m <= env.r_keepin_m"""
    return f"must be <= env.r_keepin_m ({r_keep})" if r_max > r_keep else None


@cross_rule("env.init_r_min_m", "env.r_collision_m", "env.init_r_max_m")
def _init_shell(r_min, r_coll, r_max):
    """env.r_collision_m < env.init_r_min_m <= env.init_r_max_m"""
    if not r_coll < r_min <= r_max:
        return f"must be in (env.r_collision_m, env.init_r_max_m] = ({r_coll}, {r_max}]"
    return None


@cross_rule("env.tau_max_s", "env.tau_min_s")
def _coast_range(tau_max, tau_min):
    """env.tau_max_s >= env.tau_min_s"""
    return f"must be >= env.tau_min_s ({tau_min})" if tau_max < tau_min else None


@cross_rule("ppo.batch_size", "ppo.n_envs", "ppo.n_steps")
def _minibatch_in_rollout(batch, n_envs, n_steps):
    """ppo.batch_size <= ppo.n_envs * ppo.n_steps (a minibatch is part of one rollout)"""
    if batch > n_envs * n_steps:
        return f"exceeds the rollout of ppo.n_envs * ppo.n_steps = {n_envs * n_steps} decisions"
    return None


@cross_rule("mesh.truncation", "mesh.voxel_size")
def _truncation_covers_voxel(truncation, voxel):
    """mesh.truncation >= mesh.voxel_size (the TSDF band spans at least one voxel)"""
    return f"must be >= mesh.voxel_size ({voxel})" if truncation < voxel else None


@cross_rule("sweep.seeds")
def _sweep_has_two_seeds(seeds):
    """sweep.seeds is empty (no sweep) or lists at least 2 seeds (statistics over seeds need two)"""
    return "lists one seed: a sweep needs at least 2 (or [] for none)" if len(seeds) == 1 else None


VALUE_RULES: tuple[CrossRule, ...] = (
    _axes_differ,
    _span_holds_wings,
    _densify_window,
    _cap_above_init,
    _psnr_band,
    _geo_band,
    _fisher_band,
    _val_contexts_in_range,
    _inspect_beyond_collision,
    _keepin_beyond_inspect,
    _init_inside_keepin,
    _init_shell,
    _coast_range,
    _minibatch_in_rollout,
    _truncation_covers_voxel,
    _sweep_has_two_seeds,
)
"""The rules between config values that need nothing but the values: part of
``splatrl.validation.CROSS_RULES``, and the rules a typed section checks at construction."""


# --------------------------------------------------------------------------------------------------
# One spelling per number (job keys)


def _canon(value, node: dict | None, doc: dict):
    if node is None:
        return value
    while "$ref" in node:
        node = doc["definitions"][node["$ref"].rsplit("/", 1)[-1]]
    t = node.get("type")
    types = set(t) if isinstance(t, list) else {t}
    if isinstance(value, dict):
        props = node.get("properties", {})
        return {k: _canon(v, props.get(k), doc) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        items = node.get("items") if isinstance(node.get("items"), dict) else None
        return [_canon(v, items, doc) for v in value]
    if isinstance(value, (int, float)) and not isinstance(value, bool) and "number" in types and "integer" not in types:
        return float(value) + 0.0  # 20 -> 20.0, -0.0 -> 0.0
    return value


def canonical(cfg: dict) -> dict:
    """A copy of ``cfg`` where every number-typed value is a float (``20`` and ``20.0`` become one
    value, so equal configs give equal job keys); integers stay ints, unknown keys unchanged."""
    doc = schema()
    return _canon(copy.deepcopy(cfg), doc, doc)


# --------------------------------------------------------------------------------------------------
# Typed sections


def from_dict(cls, d: dict, section: str):
    """Build dataclass ``cls`` from the complete mapping ``d`` of config section ``section``.

    An unknown key, a missing key (the schema's ``required``) or a bad value raises ConfigError
    naming the dotted key; the values are validated by the section's ``__post_init__`` (schema and
    value rules, see :class:`Section`).
    """
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise ConfigError(
            f"config key '{section}.{unknown[0]}': unknown key for {cls.__name__}; valid keys: {', '.join(names)}"
        )
    if set(names) - set(d):
        validate_section(section, d)  # names the first missing key the schema requires
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for k, v in d.items():
        # YAML lists become tuples where the dataclass says tuple (hashable, frozen dataclasses).
        if typing.get_origin(hints[k]) is tuple and isinstance(v, list):
            v = tuple(v)
        kwargs[k] = v
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config section '{section}': {e}") from e


class Section:
    """Base of the typed config sections: ``Cls.from_config(cfg)`` builds one from a loaded config.

    The fields have no defaults: every value comes from a config (``config/config.yaml`` and its
    overlays). Unknown or missing keys and bad values raise ConfigError naming the key.
    Construction (also direct, or ``dataclasses.replace``) validates the values with
    :func:`validate_section`: a subclass states no checks of its own. A subclass that needs a
    ``__post_init__`` (e.g. to convert a value) calls ``super().__post_init__()``.
    """

    section: ClassVar[str]

    def __post_init__(self) -> None:
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        validate_section(self.section, values)

    @classmethod
    def from_dict(cls, d: dict):
        """Build the section from its complete config mapping ``cfg[cls.section]``."""
        if not isinstance(d, Mapping):
            raise ConfigError(f"config key '{cls.section}': a mapping is required, got {type(d).__name__}")
        return from_dict(cls, dict(d), cls.section)

    @classmethod
    def from_config(cls, cfg: dict, **changes):
        """The section of the whole config ``cfg``, with ``changes`` to some of its values."""
        if cls.section not in cfg:
            raise ConfigError(f"config key '{cls.section}': missing key (a required section)")
        return cls.from_dict({**cfg[cls.section], **changes})

    @classmethod
    def default(cls, **changes):
        """The section as ``config/config.yaml`` states it (:func:`default_config`), with
        ``changes``: for library calls and tests that have no config of their own."""
        return cls.from_config(default_config(), **changes)
