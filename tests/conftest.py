import contextlib
import os
import re
from pathlib import Path

import pytest

# The pinned numeric recipe before anything imports numpy or torch (pytest and its plugins do not:
# tests/test_numerics.py checks that this process computes under it); the subprocesses the tests
# start inherit it.
import splatrl  # noqa: F401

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


@contextlib.contextmanager
def no_figure_files():
    """For a test of a stage's numbers: inside, matplotlib figures are built but neither rendered
    nor written (``Figure.savefig`` does nothing), which saves most of a summary stage's time. Each
    such stage has a test of its figures as well (:func:`assert_figure`, marked slow where it
    takes long)."""
    import matplotlib.figure

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(matplotlib.figure.Figure, "savefig", lambda self, *args, **kwargs: None)
        yield


@pytest.fixture
def without_figure_files():
    """:func:`no_figure_files` for one test."""
    with no_figure_files():
        yield


@pytest.fixture(scope="session")
def target():
    from splatrl.target import TargetConfig, build_target

    return build_target(TargetConfig.default())


def pdf_page_sizes(path: Path) -> list[tuple[float, float]]:
    """The page sizes [pt] of a PDF as matplotlib writes it, after checking its header, that it
    ends with its cross-reference table (a truncated file does not) and that its page tree counts
    exactly the pages found."""
    data = Path(path).read_bytes()
    assert data.startswith(b"%PDF-"), f"{path}: no PDF header"
    end = re.search(rb"startxref\s+(\d+)\s+%%EOF\s*$", data)
    assert end and data[int(end.group(1)):int(end.group(1)) + 4] == b"xref", f"{path}: no cross-reference table at its end"
    count = re.search(rb"/Type /Pages\b[^>]*?/Count (\d+)", data)
    boxes = [[float(v) for v in m.groups()] for m in re.finditer(
        rb"/Type /Page\b[^>]*?/MediaBox \[ *([-\d.]+) +([-\d.]+) +([-\d.]+) +([-\d.]+) *\]", data)]
    assert count and int(count.group(1)) == len(boxes) > 0, f"{path}: page tree and pages disagree"
    return [(x1 - x0, y1 - y0) for x0, y0, x1, y1 in boxes]


def assert_figure(path: Path, min_width: int = 300, min_height: int = 200, *, pdf: bool) -> None:
    """A written figure: a PNG at least ``min_width`` x ``min_height`` px that is not blank (its
    pixels vary, some are dark). ``pdf``: the stage also writes the figure as a one-page PDF of the
    PNG's proportions (the same figure; a different one or a truncated file fails); else it writes
    no PDF beside the PNG."""
    import numpy as np
    from PIL import Image

    path = Path(path)
    img = np.asarray(Image.open(path).convert("L"), dtype=float)
    assert img.shape[1] >= min_width and img.shape[0] >= min_height, (path, img.shape)
    assert img.std() > 5.0, f"{path} looks blank (pixel std {img.std():.2f})"
    assert (img < 128).mean() > 0.005, f"{path} has almost no dark pixels (no lines or text)"
    if not pdf:
        assert not path.with_suffix(".pdf").exists(), f"{path.with_suffix('.pdf')} is written too"
        return
    (page,) = pdf_page_sizes(path.with_suffix(".pdf"))
    height, width = img.shape
    # PNG and PDF of one figure: width / height agree to the PNG's rounding to whole pixels
    assert abs(width - height * page[0] / page[1]) <= 1.5, (path, img.shape, page)


def load_script(relpath: str):
    """A script of the repository (e.g. ``workflow/scripts/ppo_equivalence.py``) as a module, for
    the tests of the records it writes."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / relpath
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod

