import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Tests share 2 cores with whatever else runs; keep torch from oversubscribing.
os.environ.setdefault("OMP_NUM_THREADS", "2")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def base_config():
    from splatrl.pipeline import load_config

    return load_config([ROOT / "config" / "config.yaml"])


@pytest.fixture(scope="session")
def target():
    from splatrl.target import build_target

    return build_target()
