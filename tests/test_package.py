"""The library stands alone: a wheel of the package, installed outside the checkout, finds its
default config (package data) and makes both envs with their defaults."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import gymnasium as gym
import splatrl, splatrl.env
from splatrl.config import DEFAULT_CONFIG_PATH, default_config
assert splatrl.__file__.startswith(SITE), splatrl.__file__  # the installed copy, not the checkout
assert DEFAULT_CONFIG_PATH.is_file() and not DEFAULT_CONFIG_PATH.is_symlink(), DEFAULT_CONFIG_PATH
assert default_config()["env"]["budget"] > 0
for name in ("splatrl/SplatRLInspection-v0", "splatrl/CoverageInspection-v0"):
    env = gym.make(name)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape, name
print("ok")
"""


def test_the_default_config_is_package_data():
    from splatrl.config import DEFAULT_CONFIG_PATH

    assert DEFAULT_CONFIG_PATH.parent == ROOT / "src" / "splatrl"
    assert DEFAULT_CONFIG_PATH.resolve() == (ROOT / "config" / "config.yaml").resolve()  # one file: a link to it


@pytest.mark.slow
def test_an_installed_wheel_makes_both_envs_with_defaults(tmp_path):
    """pip wheel of the checkout, installed into a folder outside it (its dependencies: this
    environment's), run from another folder: the envs need no repository (slow: builds the wheel)."""
    wheels, site, cwd = tmp_path / "wheels", tmp_path / "site", tmp_path / "elsewhere"
    cwd.mkdir()
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(ROOT)], check=True,
                   cwd=ROOT)  # fmt: skip
    (wheel,) = wheels.glob("splatrl-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True)
    env = {**os.environ, "PYTHONPATH": str(site)}
    p = subprocess.run([sys.executable, "-c", f"SITE = {str(site)!r}\n" + PROBE], cwd=cwd, env=env,
                       capture_output=True, text=True)  # fmt: skip
    assert p.returncode == 0 and p.stdout.strip().endswith("ok"), (p.stdout + p.stderr)[-3000:]
