"""Helpers of the end-to-end tests: Snakemake in a fresh work dir, and its dry-run job counts."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def snakemake(workdir: Path, *args: str, check: bool = True, env: dict | None = None,
              timeout: float = 1800) -> subprocess.CompletedProcess:
    """``snakemake -s <repo>/Snakefile -d workdir *args`` with this interpreter's environment
    (``env`` replaces it); raises with the output's tail when ``check`` and it fails."""
    env = dict(os.environ if env is None else env)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    cmd = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(workdir), *args]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout, cwd=workdir)
    if check and p.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed:\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}")
    return p


def scheduled(p: subprocess.CompletedProcess) -> dict[str, int]:
    """Rule name -> count of jobs a dry run would execute (from its job-stats table)."""
    table = re.search(r"^job\s+count\n[-\s]+\n(.*?)^total", p.stdout + p.stderr, flags=re.M | re.S)
    if table is None:
        return {}
    rows = (line.split() for line in table.group(1).strip().splitlines())
    return {name: int(n) for name, n in rows if name != "all"}


def new_workdir(tmp_path_factory, name: str) -> Path:
    """A fresh work dir holding a copy of the repository's config/."""
    wd = tmp_path_factory.mktemp(name)
    shutil.copytree(ROOT / "config", wd / "config")
    return wd
