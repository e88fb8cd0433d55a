from pathlib import Path

import pytest

from splatrl.config import ConfigError, deep_update
from splatrl.pipeline import load_config, validate  # every cross rule registered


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


def test_missing_key_is_named(base_config):
    cfg = deep_update(base_config, {})
    del cfg["dataset"]["n_train"]
    with pytest.raises(ConfigError, match=r"'dataset.n_train': missing key"):
        validate(cfg)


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
    """Every typed section has a schema section naming exactly its fields, the default config
    builds it, and its dataclass defaults pass the schema and rules too."""
    import dataclasses

    from splatrl.config import from_dict, schema

    props = schema()["properties"]
    classes = _section_classes()
    assert {"target", "orbit", "dataset", "env", "coverage", "gs", "psnr_grid", "reward_model"} <= set(classes)
    for section, cls in classes.items():
        fields = {f.name for f in dataclasses.fields(cls)}
        assert section in props, f"typed section {cls.__name__} has no schema section {section!r}"
        assert set(props[section]["properties"]) == fields, section
        from_dict(cls, base_config[section], section)
        cls()  # the paper defaults are valid values


def test_typed_defaults_are_the_paper_scale_config(repo_root):
    """The dataclass defaults (for library calls such as ``GSConfig()``) are the values of
    config/config.yaml + config/paper.yaml: one set of paper-scale values, checked here."""
    import dataclasses

    cfg = load_config([repo_root / "config" / "config.yaml", repo_root / "config" / "paper.yaml"])
    for section, cls in _section_classes().items():
        defaults = {f.name: getattr(cls(), f.name) for f in dataclasses.fields(cls)}
        defaults = {k: list(v) if isinstance(v, tuple) else v for k, v in defaults.items()}
        assert defaults == cfg[section], section


def test_typed_sections_state_no_checks_of_their_own():
    """The schema and the rule table are the only validators: no typed section defines its own
    ``__post_init__`` checks (one that converts values calls the base class first)."""
    import inspect

    from splatrl.config import Section

    for section, cls in _section_classes().items():
        post = cls.__dict__.get("__post_init__")
        if post is not None:
            src = inspect.getsource(post)
            assert "super().__post_init__()" in src and "raise" not in src, cls.__name__


def test_every_section_and_key_is_required(base_config):
    """Dropping any one section or key of the schema from the default config fails validation,
    naming it (the check of the schema's ``required``)."""
    from splatrl.config import schema

    for section, node in schema()["properties"].items():
        cfg = deep_update(base_config, {})
        del cfg[section]
        with pytest.raises(ConfigError, match=rf"'{section}': missing key"):
            validate(cfg)
        for key in node.get("properties", {}):
            cfg = deep_update(base_config, {})
            del cfg[section][key]
            with pytest.raises(ConfigError, match=rf"'{section}\.{key}': missing key"):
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


def test_typed_section_uses_the_same_checks():
    """Direct construction runs the schema and the section's own rules (one source of checks)."""
    from splatrl.gs.config import GSConfig
    from splatrl.reward.config import PSNRGridConfig

    with pytest.raises(ConfigError, match=r"'gs.iterations': 0 is less than the minimum of 1"):
        GSConfig(iterations=0)
    with pytest.raises(ConfigError, match=r"'gs.densify_from'.*gs.densify_until"):
        GSConfig(densify_from=10, densify_until=5)
    with pytest.raises(ConfigError, match=r"'psnr_grid.psnr_low_db'"):
        PSNRGridConfig(psnr_low_db=40.0)
    with pytest.raises(ConfigError, match=r"'gs.iteration': unknown key for GSConfig; valid keys: iterations"):
        GSConfig.from_dict({"iteration": 3})
    # Facts that used to sit in only one of schema and dataclass now hold in both uses.
    from splatrl.env import EnvConfig
    from splatrl.render.dataset import DatasetConfig

    with pytest.raises(ConfigError, match=r"'dataset.n_sun_contexts': 1 is less than the minimum of 2"):
        DatasetConfig(n_sun_contexts=1)
    with pytest.raises(ConfigError, match=r"'env.r_inspect_m'.*env.r_collision_m"):
        validate(deep_update(load_config([Path(__file__).parents[1] / "config" / "config.yaml"]),
                             {"env": {"r_inspect_m": 0.5}}))
    with pytest.raises(ConfigError, match=r"'env.r_inspect_m'"):
        EnvConfig(r_inspect_m=0.5)


def test_gs_enums_match_the_code():
    """The schema's allowed GS backends are the rasterizer's."""
    from splatrl.config import schema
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
