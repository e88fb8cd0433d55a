"""Running a study's jobs: Snakemake on some stage folders of the default config, with an overlay
and a seed (shared by ``ppo_equivalence.py`` and ``capture_points_study.py``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def snakemake_jobs(jobs, overlay: dict, name: str, seed: int, cores: int, label: str) -> None:
    """``snakemake`` the folders of ``jobs`` (planned :class:`splatrl.pipeline.keys.Job` s) in the
    repository's ``results/``, with ``overlay`` (written to ``results/.<name>.yaml``) on the default
    config and ``seed``; prints the command after ``label``; raises if Snakemake fails."""
    targets = [str(Path("results") / j.stage / j.key) for j in jobs]
    path = ROOT / "results" / f".{name}.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(overlay))
    cmd = [sys.executable, "-m", "snakemake", *targets, "--cores", str(cores), "--configfile", str(path),
           "--config", f"seed={seed}"]  # fmt: skip
    print(f"{label}: {' '.join(cmd)}", flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)
