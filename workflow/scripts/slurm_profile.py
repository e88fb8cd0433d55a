"""Write the per-rule sizes of the SLURM profile from the stage table.

    python workflow/scripts/slurm_profile.py           # rewrite workflow/profiles/slurm/config.yaml
    python workflow/scripts/slurm_profile.py --check   # exit 1 when the profile is not what the table gives

workflow/stages.yaml holds each stage's `cluster` sizes (and those of the other rules that run a
command); the profile's `set-resources` and `set-threads` below its marker line are generated
from them, so the rules (workflow/rules/stages.smk) and the cluster read one table. Everything above
the marker (executor, default resources, comments) is the profile's own.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
TABLE = ROOT / "workflow" / "stages.yaml"
PROFILE = ROOT / "workflow" / "profiles" / "slurm" / "config.yaml"
MARKER = "# --- generated from workflow/stages.yaml by workflow/scripts/slurm_profile.py; edit the table, not below ---"
CLUSTER_KEYS = {"runtime", "mem_mb", "cpus_per_task", "gpu"}


def cluster_rows(table: dict) -> dict[str, dict]:
    """Rule name -> its cluster sizes: ``<stage>_job`` per stage row, and the other rules by name.
    Raises ValueError naming the row whose sizes are missing or unknown."""
    rows = {f"{s}_job": r for s, r in (table.get("stages") or {}).items()}
    rows.update(table.get("rules") or {})
    out = {}
    for rule, row in rows.items():
        c = (row or {}).get("cluster")
        if not isinstance(c, dict) or not {"runtime", "mem_mb", "cpus_per_task"} <= set(c) or set(c) - CLUSTER_KEYS:
            raise ValueError(f"{TABLE}: row {rule.removesuffix('_job')!r}: cluster must give runtime, mem_mb and "
                             f"cpus_per_task (and optionally gpu), got {c!r}")  # fmt: skip
        out[rule] = c
    return out


def generated(table: dict) -> str:
    """The profile text below the marker: ``set-resources`` and ``set-threads`` of every rule."""
    lines = ["set-resources:"]
    rows = cluster_rows(table)
    for rule, c in rows.items():
        lines += [f"  {rule}:", f"    runtime: {int(c['runtime'])}", f"    mem_mb: {int(c['mem_mb'])}",
                  f"    cpus_per_task: {int(c['cpus_per_task'])}"]  # fmt: skip
        if c.get("gpu"):
            lines.append("    slurm_extra: \"'--gres=gpu:1'\"")
    lines.append("set-threads:")
    lines += [f"  {rule}: {int(c['cpus_per_task'])}" for rule, c in rows.items()]
    return "\n".join(lines) + "\n"


def profile_text(table: dict, current: str) -> str:
    """``current`` (the profile) with everything below its marker line replaced by :func:`generated`."""
    head, sep, _ = current.partition(MARKER)
    if not sep:
        raise ValueError(f"{PROFILE}: marker line not found: {MARKER}")
    return head + MARKER + "\n" + generated(table)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 when the profile differs")
    args = ap.parse_args(argv)
    table = yaml.safe_load(TABLE.read_text())
    current = PROFILE.read_text()
    want = profile_text(table, current)
    if args.check:
        if want != current:
            print(f"{PROFILE} is not what {TABLE} gives: run python workflow/scripts/slurm_profile.py", file=sys.stderr)
            return 1
        print(f"{PROFILE}: matches {TABLE}")
        return 0
    PROFILE.write_text(want)
    print(f"wrote {PROFILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
