import pytest

from splatrl.config import ConfigError, deep_update, load_config, validate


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
    from splatrl.env import CoverageConfig, EnvConfig
    from splatrl.gs.config import GSConfig
    from splatrl.orbit import OrbitConfig
    from splatrl.render.dataset import DatasetConfig
    from splatrl.reward.config import PSNRGridConfig, RewardModelConfig
    from splatrl.target import TargetConfig

    return {
        "target": TargetConfig,
        "orbit": OrbitConfig,
        "dataset": DatasetConfig,
        "env": EnvConfig,
        "coverage": CoverageConfig,
        "gs": GSConfig,
        "psnr_grid": PSNRGridConfig,
        "reward_model": RewardModelConfig,
    }


def test_schema_and_typed_configs_agree(base_config):
    """Every schema section names exactly its dataclass's fields, and the default config builds it."""
    import dataclasses

    from splatrl.config import from_dict, schema

    props = schema()["properties"]
    for section, cls in _section_classes().items():
        fields = {f.name for f in dataclasses.fields(cls)}
        assert set(props[section]["properties"]) == fields, section
        assert set(props[section]["required"]) == fields, section
        from_dict(cls, base_config[section], section)
