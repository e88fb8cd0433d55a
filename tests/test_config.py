import re

import pytest

from splatrl.config import ConfigError, deep_update, schema
from splatrl.validation import load_config, validate


def test_default_tiny_paper_configs_validate(repo_root):
    for overlay in ([], ["tiny.yaml"], ["paper.yaml"]):
        load_config([repo_root / "config" / "config.yaml", *[repo_root / "config" / o for o in overlay]])


@pytest.mark.parametrize(
    "override, key, words",
    [
        ({"dataset": {"n_train": -5}}, "dataset.n_train", "minimum"),
        ({"dataset": {"withheld_fraction": 1.0}}, "dataset.withheld_fraction", "maximum"),
        ({"dataset": {"width": "wide"}}, "dataset.width", "not of type"),
        ({"dataset": {"n_trian": 5}}, "dataset.n_trian", "unknown key"),
        ({"orbit": {"altitude_m": 10.0}}, "orbit.altitude_m", "minimum"),
        ({"target": {"wing_axis": "w"}}, "target.wing_axis", "not one of"),
        ({"bogus_section": {}}, "bogus_section", "unknown key"),
        ({"seed": 1.5}, "seed", "not of type"),
    ],
)
def test_bad_values_name_the_key(base_config, override, key, words):
    with pytest.raises(ConfigError) as e:
        validate(deep_update(base_config, override))
    msg = str(e.value)
    assert f"'{key}'" in msg and words in msg, msg


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config([tmp_path / "nope.yaml"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config([bad])


def test_overlay_merges_deeply(repo_root):
    cfg = load_config([repo_root / "config" / "config.yaml", repo_root / "config" / "tiny.yaml"])
    assert cfg["dataset"]["width"] == 48
    assert cfg["dataset"]["withheld_fraction"] == pytest.approx(5 / 6)  # kept from the base


def _section_classes():
    """Every typed section of the package: the subclasses of ``Section`` found by importing every
    ``splatrl`` module (so a section added anywhere is checked without editing this test)."""
    import importlib
    import pkgutil

    import splatrl
    from splatrl.config import Section

    for mod in pkgutil.walk_packages(splatrl.__path__, "splatrl."):
        if not any(part.startswith("_") for part in mod.name.split(".")):  # compiled extensions are private
            importlib.import_module(mod.name)

    def subclasses(cls):
        for sub in cls.__subclasses__():
            yield sub
            yield from subclasses(sub)

    found = {}
    for cls in subclasses(Section):
        assert cls.section not in found or found[cls.section] is cls, f"two classes for section {cls.section}"
        found[cls.section] = cls
    return found


def test_schema_and_typed_configs_agree(base_config):
    """Every typed section has a schema section naming exactly its fields, all required, and the
    default config builds it."""
    import dataclasses

    from splatrl.config import from_dict

    props = schema()["properties"]
    classes = _section_classes()
    assert {"target", "orbit", "dataset", "env", "coverage", "gs", "psnr_grid", "reward_model"} <= set(classes)
    for section, cls in classes.items():
        fields = {f.name for f in dataclasses.fields(cls)}
        assert section in props, f"typed section {cls.__name__} has no schema section {section!r}"
        assert set(props[section]["properties"]) == fields, section
        assert set(props[section]["required"]) == fields, section
        built = from_dict(cls, base_config[section], section)
        assert built == cls.from_config(base_config) == cls.default(), section


def test_typed_sections_have_no_defaults():
    """The values of a typed section come from the config, never from a default of its own: no
    field has one (a library call without a config uses ``Cls.default()``, config/config.yaml's)."""
    import dataclasses

    from splatrl.stats.config import MechanismConfig

    for cls in [*_section_classes().values(), MechanismConfig]:
        with_default = [f.name for f in dataclasses.fields(cls)
                        if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING]
        assert not with_default, f"{cls.__name__} has defaults: {with_default}"


def test_default_config_is_config_yaml(repo_root):
    """``default_config()``, the values of library calls without a config, is config/config.yaml
    as the pipeline loads it (a fresh copy each time)."""
    from splatrl.config import default_config

    loaded = load_config([repo_root / "config" / "config.yaml"])
    cfg = default_config()
    assert cfg == loaded
    cfg["gs"]["iterations"] = -1
    assert default_config() == loaded


def test_typed_sections_state_no_checks_of_their_own():
    """The schema and the rule table are the only validators: no typed section defines its own
    ``__post_init__`` checks (one that converts values calls the base class first)."""
    import inspect

    for section, cls in _section_classes().items():
        post = cls.__dict__.get("__post_init__")
        if post is not None:
            src = inspect.getsource(post)
            assert "super().__post_init__()" in src and "raise" not in src, cls.__name__


def _required_keys(node, prefix=""):
    """Dotted keys of every ``required`` list of the schema, nested objects included."""
    for key in node.get("required", []):
        dotted = f"{prefix}{key}"
        yield dotted
        child = node["properties"][key]
        if child.get("type") == "object" and "properties" in child:
            yield from _required_keys(child, dotted + ".")


def test_schema_requires_every_key():
    """The schema's ``required`` lists are what is enforced, so they must name every key: the code
    holds no default that could stand in for a missing one (a key left out of ``required`` would be
    a KeyError inside a stage instead of a config error)."""

    def objects(node, path):
        if isinstance(node, dict):
            if node.get("type") == "object" and "properties" in node:
                yield path or "<top level>", node
            for k, v in node.items():
                yield from objects(v, f"{path}.{k}" if path else k)

    found = list(objects(schema(), ""))
    assert len(found) > 20
    for path, node in found:
        assert list(node.get("required", [])) == list(node["properties"]), path


@pytest.mark.parametrize("dotted", list(_required_keys(schema())))
def test_a_missing_required_key_is_named(base_config, dotted):
    """Dropping any key the schema requires (a section, a key, a nested key) fails naming it."""
    cfg = deep_update(base_config, {})
    *parents, last = dotted.split(".")
    node = cfg
    for part in parents:
        node = node[part]
    del node[last]
    with pytest.raises(ConfigError, match=rf"config key '{re.escape(dotted)}': missing key"):
        validate(cfg)


# One case per kind of invalid config: the dotted key the message must name and words of the rule
# or the allowed values.
INVALID = {
    "densify_from_after_until": ({"gs": {"densify_from": 3000, "densify_until": 2000}}, "gs.densify_from",
                                 "gs.densify_until"),
    "cap_below_init_points": ({"gs": {"max_gaussians": 100, "init_points": 500}}, "gs.max_gaussians",
                              "gs.init_points"),
    "psnr_band_reversed": ({"psnr_grid": {"psnr_low_db": 35.0, "psnr_high_db": 20.0}}, "psnr_grid.psnr_low_db",
                           "psnr_high_db"),
    "psnr_band_empty": ({"psnr_grid": {"psnr_low_db": 30, "psnr_high_db": 30.0}}, "psnr_grid.psnr_low_db",
                        "psnr_high_db"),
    "val_context_out_of_range": ({"reward_model": {"val_contexts": [0, 24]}}, "reward_model.val_contexts",
                                 "0..23"),
    "val_contexts_leave_none": ({"dataset": {"n_sun_contexts": 2}, "reward_model": {"val_contexts": [0, 1]}},
                                "reward_model.val_contexts", "none left"),
    "val_contexts_hold_out_every_lit_one": ({"dataset": {"n_sun_contexts": 8},
                                             "reward_model": {"val_contexts": [0, 1, 2, 6, 7]}},
                                            "reward_model.val_contexts", "eclipse only"),
    "integral_float_for_integer": ({"dataset": {"n_train": 150.0}}, "dataset.n_train", "integer"),
    "nan_number": ({"gs": {"lr_means": float("nan")}}, "gs.lr_means", "finite number"),
    "bool_for_integer": ({"seed": True}, "seed", "integer"),
    "unknown_key_lists_valid_keys": ({"dataset": {"n_trian": 5}}, "dataset.n_trian", "n_train, withheld_fraction"),
    "unknown_section_lists_sections": ({"gss": {}}, "gss", "psnr_grid"),
    "camera_inside_target": ({"dataset": {"camera_distance_m": 2.0}, "target": {"span_m": 5.0}},
                             "dataset.camera_distance_m", "bounding radius"),
    "wing_axis_equals_panel_normal": ({"target": {"wing_axis": "x", "panel_normal": "x"}}, "target.panel_normal",
                                      "wing_axis"),
    "span_without_wings": ({"target": {"span_m": 0.8}}, "target.span_m", "no room"),
    "below_minimum": ({"dataset": {"n_train": -5}}, "dataset.n_train", ">= 1"),
    "above_maximum": ({"dataset": {"withheld_fraction": 1.0}}, "dataset.withheld_fraction", "< 1"),
    "not_in_enum": ({"target": {"wing_axis": "w"}}, "target.wing_axis", "one of 'x', 'y', 'z'"),
    "wrong_type": ({"dataset": {"width": "wide"}}, "dataset.width", "integer"),
    "inspect_inside_collision": ({"env": {"r_inspect_m": 0.5}}, "env.r_inspect_m", "env.r_collision_m"),
    "keepin_inside_inspect": ({"env": {"r_keepin_m": 100.0}}, "env.r_keepin_m", "env.r_inspect_m"),
    "init_shell_outside_keepin": ({"env": {"init_r_max_m": 2000.0}}, "env.init_r_max_m", "env.r_keepin_m"),
    "init_shell_reversed": ({"env": {"init_r_min_m": 300.0}}, "env.init_r_min_m", "env.init_r_max_m"),
    "coast_range_reversed": ({"env": {"tau_min_s": 400.0}}, "env.tau_max_s", "env.tau_min_s"),
    "minibatch_beyond_rollout": ({"ppo": {"batch_size": 100000}}, "ppo.batch_size", "ppo.n_envs * ppo.n_steps"),
    "tsdf_band_below_voxel": ({"mesh": {"voxel_size": 0.05, "truncation": 0.01}}, "mesh.truncation",
                              "mesh.voxel_size"),
    "withheld_part_unknown": ({"metrics": {"withheld_part": "wing"}}, "metrics.withheld_part", "wing_pos"),
    "primary_metric_unknown": ({"sweep": {"primary_metric": "psnr"}}, "sweep.primary_metric", "chamfer"),
}


@pytest.mark.parametrize("kind", sorted(INVALID))
def test_invalid_kind_is_named(base_config, kind):
    override, key, words = INVALID[kind]
    with pytest.raises(ConfigError) as e:
        validate(deep_update(base_config, override))
    msg = str(e.value)
    assert f"config key '{key}'" in msg and words in msg, msg


@pytest.mark.parametrize("section", ["gs", "psnr_grid", "reward_model"])
def test_missing_section_is_a_config_error_in_plan(tmp_path, repo_root, section, capsys):
    """A config without a section stops ``splatrl plan`` with the key's name (no traceback)."""
    import yaml

    from splatrl.cli import main

    cfg = yaml.safe_load((repo_root / "config" / "config.yaml").read_text())
    del cfg[section]
    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump(cfg))
    assert main(["plan", "--base", str(base), "--results", str(tmp_path / "results")]) == 2
    err = capsys.readouterr().err
    assert f"config key '{section}': missing key" in err and "Traceback" not in err


def test_typed_section_uses_the_same_checks(base_config):
    """Construction runs the schema and the section's own value rules (one source of checks)."""
    import dataclasses

    from splatrl.env import EnvConfig
    from splatrl.gs.config import GSConfig
    from splatrl.render.dataset import DatasetConfig
    from splatrl.reward.config import PSNRGridConfig

    with pytest.raises(ConfigError, match=r"'gs.iterations': 0 is less than the minimum of 1"):
        GSConfig.default(iterations=0)
    with pytest.raises(ConfigError, match=r"'gs.densify_from'.*gs.densify_until"):
        GSConfig.default(densify_from=10, densify_until=5)
    with pytest.raises(ConfigError, match=r"'gs.densify_from'.*gs.densify_until"):
        dataclasses.replace(GSConfig.default(), densify_from=10, densify_until=5)
    with pytest.raises(ConfigError, match=r"'psnr_grid.psnr_low_db'"):
        PSNRGridConfig.from_config(base_config, psnr_low_db=40.0)
    with pytest.raises(ConfigError, match=r"'gs.iteration': unknown key for GSConfig; valid keys: iterations"):
        GSConfig.from_dict({"iteration": 3})
    with pytest.raises(ConfigError, match=r"'gs.lr_means': missing key"):
        GSConfig.from_dict({k: v for k, v in base_config["gs"].items() if k != "lr_means"})
    with pytest.raises(ConfigError, match=r"'dataset.n_sun_contexts': 1 is less than the minimum of 2"):
        DatasetConfig.default(n_sun_contexts=1)
    with pytest.raises(ConfigError, match=r"'env.r_inspect_m'.*env.r_collision_m"):
        validate(deep_update(base_config, {"env": {"r_inspect_m": 0.5}}))
    with pytest.raises(ConfigError, match=r"'env.r_inspect_m'"):
        EnvConfig.default(r_inspect_m=0.5)


# One violation of each rule between values, by the rule's keys: a rule without a case here fails
# test_every_cross_rule_has_a_case (so a new rule is tested as it is added).
RULE_CASES = {
    ("target.panel_normal", "target.wing_axis"): {"target": {"wing_axis": "x", "panel_normal": "x"}},
    ("target.span_m", "target.bus_diameter_m", "target.wing_gap_m"): {"target": {"span_m": 0.8}},
    ("gs.densify_from", "gs.densify_until"): {"gs": {"densify_from": 3000, "densify_until": 2000}},
    ("gs.max_gaussians", "gs.init_points"): {"gs": {"max_gaussians": 100, "init_points": 500}},
    ("psnr_grid.psnr_low_db", "psnr_grid.psnr_high_db"): {"psnr_grid": {"psnr_low_db": 35.0, "psnr_high_db": 20.0}},
    ("geo_grid.error_low", "geo_grid.error_high"): {"geo_grid": {"error_low": 0.6, "error_high": 0.5}},
    ("reward_model.val_contexts", "dataset.n_sun_contexts"): {"reward_model": {"val_contexts": [0, 24]}},
    ("env.r_inspect_m", "env.r_collision_m"): {"env": {"r_inspect_m": 0.5}},
    ("env.r_keepin_m", "env.r_inspect_m"): {"env": {"r_keepin_m": 100.0}},
    ("env.init_r_max_m", "env.r_keepin_m"): {"env": {"init_r_max_m": 2000.0}},
    ("env.init_r_min_m", "env.r_collision_m", "env.init_r_max_m"): {"env": {"init_r_min_m": 300.0}},
    ("env.tau_max_s", "env.tau_min_s"): {"env": {"tau_min_s": 400.0}},
    ("ppo.batch_size", "ppo.n_envs", "ppo.n_steps"): {"ppo": {"batch_size": 100000}},
    ("mesh.truncation", "mesh.voxel_size"): {"mesh": {"voxel_size": 0.05, "truncation": 0.01}},
    ("sweep.seeds",): {"sweep": {"seeds": [3]}},
    ("dataset.camera_distance_m", "target"): {"dataset": {"camera_distance_m": 2.0}, "target": {"span_m": 5.0}},
    ("fisher_grid.reward_low_quantile", "fisher_grid.reward_high_quantile"): {"fisher_grid": {"reward_low_quantile": 0.9, "reward_high_quantile": 0.5}},
    ("reward_model.val_contexts", "dataset.n_sun_contexts", "orbit"): {
        "dataset": {"n_sun_contexts": 8}, "reward_model": {"val_contexts": [0, 1, 2, 6, 7]}},
    ("metrics.withheld_part",): {"metrics": {"withheld_part": "wing"}},
    ("sweep.primary_metric",): {"sweep": {"primary_metric": "psnr"}},
}


def test_every_cross_rule_has_a_case():
    from splatrl.validation import CROSS_RULES

    keys = [r.keys for r in CROSS_RULES]
    assert len(set(keys)) == len(keys), "two rules between the same keys: give each case its own entry"
    assert set(keys) == set(RULE_CASES)


_FRESH_CHECK = """
import importlib, json, pkgutil, sys
import splatrl.{entry} as entry
from splatrl import config, validation
from splatrl.config import ConfigError, CrossRule, deep_update

assert entry.validate is validation.validate
cases, base = json.loads(sys.argv[1]), config.default_config()
entry.validate(base)
caught = {{}}
for keys, override in cases:
    try:
        entry.validate(deep_update(base, override))
    except ConfigError as e:
        caught[" ".join(keys)] = str(e)
n_rules = len(validation.CROSS_RULES)
for mod in pkgutil.walk_packages(__import__("splatrl").__path__, "splatrl."):
    if not any(part.startswith("_") for part in mod.name.split(".")):
        importlib.import_module(mod.name)
defined = [(m.__name__, n) for m in list(sys.modules.values()) if getattr(m, "__name__", "").startswith("splatrl")
           for n, v in vars(m).items() if isinstance(v, CrossRule) and v not in validation.CROSS_RULES]
print(json.dumps({{"caught": caught, "same_table": n_rules == len(validation.CROSS_RULES), "unlisted": defined}}))
"""


@pytest.mark.parametrize("entry", ["validation", "pipeline"])
def test_validate_checks_every_cross_rule_in_a_fresh_interpreter(repo_root, entry):
    """``splatrl.validation.validate`` (also reachable as ``splatrl.pipeline.validate``, the same
    function) rejects a violation of each rule in a fresh interpreter that imported nothing but the
    entry module: no rule waits for its module to be imported. Importing every module afterwards
    adds no rule, and no module defines a rule that the table leaves out."""
    import json
    import os
    import subprocess
    import sys

    from splatrl.validation import CROSS_RULES

    cases = [(list(k), v) for k, v in RULE_CASES.items()]
    env = {**os.environ, "PYTHONPATH": str(repo_root / "src")}
    out = subprocess.run([sys.executable, "-c", _FRESH_CHECK.format(entry=entry), json.dumps(cases)],
                         capture_output=True, text=True, env=env, cwd=repo_root, timeout=600)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    assert doc["same_table"] and doc["unlisted"] == []
    for rule in CROSS_RULES:
        msg = doc["caught"].get(" ".join(rule.keys), "")
        assert f"config key '{rule.keys[0]}'" in msg and f"(rule: {rule.doc})" in msg, (rule.keys, msg)


def test_gs_enums_match_the_code():
    """The schema's allowed GS backends are the rasterizer's."""
    from splatrl.gs.raster import BACKENDS

    assert tuple(schema()["properties"]["gs"]["properties"]["backend"]["enum"]) == tuple(BACKENDS)


def test_equal_numbers_give_equal_keys(base_config):
    """20 and 20.0 for a number-typed key are one value: same config slice, same key."""
    from splatrl.config import canonical
    from splatrl.pipeline import plan

    a = plan(deep_update(base_config, {"psnr_grid": {"psnr_low_db": 20}, "orbit": {"altitude_m": 400000}}))
    b = plan(deep_update(base_config, {"psnr_grid": {"psnr_low_db": 20.0}, "orbit": {"altitude_m": 400000.0}}))
    assert {n: j.key for n, j in a.items()} == {n: j.key for n, j in b.items()}
    c = canonical({"psnr_grid": {"psnr_low_db": 20, "width": 64}, "seed": 3, "reward_model": {"val_contexts": [0]}})
    assert c == {"psnr_grid": {"psnr_low_db": 20.0, "width": 64}, "seed": 3, "reward_model": {"val_contexts": [0]}}
    assert type(c["psnr_grid"]["psnr_low_db"]) is float and type(c["psnr_grid"]["width"]) is int
