"""Writing stage results: standard JSON (NaN/inf become null)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def json_safe(x):
    """NaN/inf → None and numpy scalars → Python, recursively, so the JSON is standard."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: Path, doc: dict) -> None:
    """Write ``doc`` as indented standard JSON (see :func:`json_safe`)."""
    path.write_text(json.dumps(json_safe(doc), indent=2, allow_nan=False))


TIMINGS_FILE = "timings.json"
"""Per stage folder: every measured duration, kept out of the result files so that two runs with
the same seed give byte-identical results (only this file differs)."""


def write_timings(out: Path, timings: dict) -> Path:
    """Merge ``timings`` (name -> seconds, or nested mappings/lists of them) into ``out/timings.json``.

    Stages call it with their own measurements; :func:`splatrl.pipeline.run_spec` adds the stage's
    wall time. Keys already in the file are replaced, others kept. Returns the file's path.
    """
    path = Path(out) / TIMINGS_FILE
    doc = json.loads(path.read_text()) if path.exists() else {}
    doc.update(timings)
    write_json(path, doc)
    return path
