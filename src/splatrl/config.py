"""Configuration: YAML loading with Snakemake's merge semantics, validation, typed sections.

Each configuration fact has one home:

* **Keys, types, ranges, allowed values** of single values: the JSON schema
  (``schemas/config.schema.yaml``, also reachable as ``workflow/schemas/``). Every key a section
  lists is required (``required`` is derived from ``properties``; a new section only adds its
  ``properties``), integers are integers (``150.0`` is not), numbers are finite.
* **Rules between values** (``gs.densify_from <= gs.densify_until``, the context range of
  ``reward_model.val_contexts``, ...): the table :data:`CROSS_RULES` below, one function per rule,
  registered with :func:`cross_rule`.
* **Values**: the config files (``config/config.yaml`` and its overlays). The schema requires every
  key, so no default hides in code for a run. The typed sections' dataclass defaults (for library
  calls such as ``GSConfig()``) are the paper-scale values, ``config.yaml`` + ``paper.yaml``; a
  test keeps them equal, and the same schema and rules check them.

The typed sections (:class:`Section` subclasses such as ``GSConfig``) carry no checks of their
own: constructing one validates its values against its schema section and the section's own
cross rules. :func:`validate` checks a whole config (schema, then every cross rule) before any job
and raises :class:`ConfigError` naming the dotted key and the allowed values or the broken rule.
:func:`canonical` gives equal numbers one spelling (``20`` and ``20.0`` for a number-typed key),
so they hash to the same job key.

Adding a section: its ``properties`` in the schema, its values in ``config/config.yaml``, its rules
between values here, and (optionally) a dataclass ``class XConfig(Section)`` with
``section = "x"`` and one field per schema key (``tests/test_config.py`` checks they agree).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, ClassVar

import yaml

SCHEMA_PATH = Path(__file__).parent / "schemas" / "config.schema.yaml"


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


def load_config(paths, overrides: dict | None = None) -> dict:
    """Load and merge config files in order (later files override earlier ones), validate, and
    return the :func:`canonical` config."""
    cfg: dict = {}
    for p in paths:
        cfg = deep_update(cfg, load_yaml(p))
    if overrides:
        cfg = deep_update(cfg, overrides)
    validate(cfg)
    return canonical(cfg)


# --------------------------------------------------------------------------------------------------
# Schema: single values


def _require_all(node):
    """Every object node with ``properties`` requires all of them (the schema states each key once)."""
    if isinstance(node, dict):
        if node.get("type") == "object" and "properties" in node:
            node["required"] = list(node["properties"])
        for v in node.values():
            _require_all(v)
    elif isinstance(node, list):
        for v in node:
            _require_all(v)
    return node


_SCHEMA_CACHE: dict = {}


def schema() -> dict:
    """The config schema with ``required`` derived from ``properties`` (cached until the file changes)."""
    mtime = SCHEMA_PATH.stat().st_mtime_ns
    if _SCHEMA_CACHE.get("mtime") != mtime:
        doc = _require_all(yaml.safe_load(SCHEMA_PATH.read_text()))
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


def validate(cfg: dict) -> None:
    """Validate a whole config: the schema (every key, its type and range), then every rule of
    :data:`CROSS_RULES`. Raises ``ConfigError`` naming the dotted key and what is allowed."""
    _raise_first(_validator(None).iter_errors(_plain(cfg)), None)
    for r in CROSS_RULES:
        r.apply(cfg)


def validate_section(section: str, values: dict) -> None:
    """Validate one section's complete values against its schema section and the rules of
    :data:`CROSS_RULES` that read only this section (how typed sections check themselves).
    A section the schema does not list is not checked here (the agreement test catches it)."""
    if section not in schema().get("properties", {}):
        return
    _raise_first(_validator(section).iter_errors(_plain(values)), section)
    for r in CROSS_RULES:
        if all(k.split(".")[0] == section and "." in k for k in r.keys):
            r.apply({section: values})


# --------------------------------------------------------------------------------------------------
# Rules between values: the single table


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


CROSS_RULES: list[CrossRule] = []


def cross_rule(*keys: str):
    """Register the decorated ``check(*values) -> str | None`` as a rule between ``keys``; its
    docstring states the rule."""

    def register(fn):
        CROSS_RULES.append(CrossRule(tuple(keys), fn, (fn.__doc__ or fn.__name__).strip()))
        return fn

    return register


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


# --------------------------------------------------------------------------------------------------
# One spelling per number (job keys)


def _canon(value, node: dict | None):
    if node is None:
        return value
    doc = schema()
    while "$ref" in node:
        node = doc["definitions"][node["$ref"].rsplit("/", 1)[-1]]
    t = node.get("type")
    types = set(t) if isinstance(t, list) else {t}
    if isinstance(value, dict):
        props = node.get("properties", {})
        return {k: _canon(v, props.get(k)) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        items = node.get("items") if isinstance(node.get("items"), dict) else None
        return [_canon(v, items) for v in value]
    if isinstance(value, (int, float)) and not isinstance(value, bool) and "number" in types and "integer" not in types:
        return float(value) + 0.0  # 20 -> 20.0, -0.0 -> 0.0
    return value


def canonical(cfg: dict) -> dict:
    """A copy of ``cfg`` where every number-typed value is a float (``20`` and ``20.0`` become one
    value, so equal configs give equal job keys); integers stay ints, unknown keys unchanged."""
    return _canon(copy.deepcopy(cfg), schema())


# --------------------------------------------------------------------------------------------------
# Typed sections


def from_dict(cls, d: dict, section: str):
    """Build dataclass ``cls`` from mapping ``d``, rejecting unknown keys (named with ``section``).

    Missing keys take the dataclass defaults; the complete values are then validated by the
    section's ``__post_init__`` (schema and cross rules, see :class:`Section`).
    """
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise ConfigError(
            f"config key '{section}.{unknown[0]}': unknown key for {cls.__name__}; valid keys: {', '.join(names)}"
        )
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
    """Base of the typed config sections: ``Cls.from_dict(cfg[Cls.section])`` builds one.

    Missing keys take the dataclass defaults; unknown keys and bad values raise ConfigError
    naming the key. Construction (also direct, ``GSConfig(iterations=0)``) validates the values
    with :func:`validate_section`: a subclass states no checks of its own. A subclass that needs
    a ``__post_init__`` (e.g. to convert a value) calls ``super().__post_init__()``.
    """

    section: ClassVar[str]

    def __post_init__(self) -> None:
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        validate_section(self.section, values)

    @classmethod
    def from_dict(cls, d=None):
        """Build the section from its config mapping (``None``: all defaults)."""
        return from_dict(cls, dict(d or {}), cls.section)


@cross_rule("sweep.seeds")
def _sweep_has_two_seeds(seeds):
    """sweep.seeds is empty (no sweep) or lists at least 2 seeds (statistics over seeds need two)"""
    return "lists one seed: a sweep needs at least 2 (or [] for none)" if len(seeds) == 1 else None
