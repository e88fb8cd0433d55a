"""Configuration: YAML loading with Snakemake's merge semantics, JSON-schema validation, typed sections.

The schema (``schemas/config.schema.yaml``, also reachable as ``workflow/schemas/``) is the single
statement of which keys exist, their types and ranges. ``validate`` turns the first violation into
a ``ConfigError`` whose message names the dotted key, before any stage runs.
"""

from __future__ import annotations

import copy
import dataclasses
import typing
from pathlib import Path
from typing import ClassVar

import yaml

SCHEMA_PATH = Path(__file__).parent / "schemas" / "config.schema.yaml"


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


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
    """Load and merge config files in order (later files override earlier ones), then validate."""
    cfg: dict = {}
    for p in paths:
        cfg = deep_update(cfg, load_yaml(p))
    if overrides:
        cfg = deep_update(cfg, overrides)
    validate(cfg)
    return cfg


def schema() -> dict:
    return yaml.safe_load(SCHEMA_PATH.read_text())


def _key_of(error) -> str:
    path = ".".join(str(p) for p in error.absolute_path)
    if error.validator == "additionalProperties":
        # jsonschema reports the parent; name the unexpected key itself.
        extra = sorted(set(error.instance) - set(error.schema.get("properties", {})))
        path = ".".join([p for p in [path] if p] + [extra[0]]) if extra else path
    if error.validator == "required":
        missing = [k for k in error.validator_value if k not in error.instance]
        path = ".".join([p for p in [path] if p] + missing[:1])
    return path or "<top level>"


def validate(cfg: dict) -> None:
    """Validate ``cfg`` against the schema; raise ``ConfigError`` naming the offending key."""
    import jsonschema

    validator = jsonschema.Draft7Validator(schema())
    errors = sorted(validator.iter_errors(cfg), key=lambda e: (len(list(e.absolute_path)), str(e.absolute_path)))
    if errors:
        e = errors[0]
        more = f" (and {len(errors) - 1} more problem(s))" if len(errors) > 1 else ""
        if e.validator == "additionalProperties":
            msg = "unknown key"
        elif e.validator == "required":
            msg = "missing key"
        else:
            msg = e.message
        raise ConfigError(f"config key '{_key_of(e)}': {msg}{more}")


def from_dict(cls, d: dict, section: str):
    """Build dataclass ``cls`` from mapping ``d``, rejecting unknown keys (named with ``section``)."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ConfigError(f"config key '{section}.{unknown[0]}': unknown key for {cls.__name__}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for k, v in d.items():
        # YAML lists become tuples where the dataclass says tuple (hashable, frozen dataclasses).
        if typing.get_origin(hints[k]) is tuple and isinstance(v, list):
            v = tuple(v)
        kwargs[k] = v
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config section '{section}': {e}") from e


class Section:
    """Base of the typed config sections: ``Cls.from_dict(cfg[Cls.section])`` builds one.

    Missing keys take the dataclass defaults; unknown keys and bad values raise ConfigError
    naming the key.
    """

    section: ClassVar[str]

    @classmethod
    def from_dict(cls, d=None):
        return from_dict(cls, dict(d or {}), cls.section)
