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
def tiny_run(tmp_path_factory) -> Path:
    """A work dir in which `snakemake --cores 2 all` on the tiny config has completed (once per
    session: the end-to-end tests and the SLURM comparison read it; none of them changes it)."""
    from e2e_helpers import new_workdir, snakemake

    wd = new_workdir(tmp_path_factory, "e2e")
    snakemake(wd, "--cores", "2", "all", "--configfile", "config/tiny.yaml")
    return wd


@pytest.fixture(scope="session")
def target():
    from splatrl.target import TargetConfig, build_target

    return build_target(TargetConfig.default())


def assert_figure(path: Path, min_width: int = 300, min_height: int = 200) -> None:
    """A written figure: a PNG at least ``min_width`` x ``min_height`` px that is not blank (its
    pixels vary), with a PDF beside it when the stage writes one (checked by its header)."""
    import numpy as np
    from PIL import Image

    path = Path(path)
    img = np.asarray(Image.open(path).convert("L"), dtype=float)
    assert img.shape[1] >= min_width and img.shape[0] >= min_height, (path, img.shape)
    assert img.std() > 5.0, f"{path} looks blank (pixel std {img.std():.2f})"
    assert (img < 128).mean() > 0.005, f"{path} has almost no dark pixels (no lines or text)"
    pdf = path.with_suffix(".pdf")
    if pdf.exists():
        assert pdf.read_bytes()[:5] == b"%PDF-", pdf
