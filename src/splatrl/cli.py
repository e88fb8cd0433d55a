"""``splatrl`` command line: one subcommand per pipeline stage, plus ``plan``.

Standalone use (no Snakemake)::

    splatrl dataset                                   # default config, runs missing upstream stages
    splatrl coarse_gs --configfile config/tiny.yaml   # overlays merge onto config/config.yaml
    splatrl dataset --set dataset.withheld_fraction=0
    splatrl plan                                      # every job's key and folder

Snakemake's rules call ``splatrl <stage> --job '<json spec>'`` with the job computed by the same
:func:`splatrl.pipeline.plan`, so both ways write the same folders.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import yaml

from splatrl.config import ConfigError, deep_update
from splatrl.core.stagefiles import StageFileError, stage_state
from splatrl.pipeline import STAGES, load_config, ordered, plan, run_spec

DEFAULT_BASE = Path("config/config.yaml")


def _parse_set(items: list[str]) -> dict:
    """``a.b=value`` pairs (value parsed as YAML) into a nested override mapping."""
    out: dict = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        node: dict = {}
        cur = node
        parts = key.split(".")
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = yaml.safe_load(raw)
        out = deep_update(out, node)
    return out


def _threads(n: int | None) -> None:
    if n:
        import torch

        torch.set_num_threads(n)


def _run_stage(args) -> int:
    _threads(args.threads)
    if args.job:
        spec = json.loads(args.job)
        if spec.get("stage") != args.stage:
            raise ConfigError(f"--job is for stage {spec.get('stage')!r}, not {args.stage!r}")
        print(run_spec(spec))
        return 0
    cfg = load_config([args.base, *args.configfile], _parse_set(args.set))
    jobs = plan(cfg)
    if args.stage not in jobs:
        raise ConfigError(f"stage {args.stage!r} is not part of this configuration's plan")
    todo = [jobs[args.stage]] if args.no_deps else ordered(jobs[args.stage])
    for job in todo:
        path = job.path(args.results)
        if path.exists():
            run_spec(job.spec(args.results))  # verifies the folder: StageFileError if corrupt
            print(f"[{job.stage}] {path} (complete)")
            continue
        print(f"[{job.stage}] running -> {path}", flush=True)
        run_spec(job.spec(args.results))
    print(jobs[args.stage].path(args.results))
    return 0


def _plan(args) -> int:
    """Print every job with its state: complete, missing, or corrupt: <file> (checked against the
    manifest in the folder's stage.json). Exit status 1 when a folder is corrupt."""
    cfg = load_config([args.base, *args.configfile], _parse_set(args.set))
    corrupt = 0
    for name, job in plan(cfg).items():
        path = job.path(args.results)
        state = stage_state(path)
        corrupt += state.startswith("corrupt")
        print(f"{name:16s} {job.key}  {path}  [{state}]")
    if corrupt:
        print(f"splatrl: {corrupt} corrupt folder(s): remove them (rm -r <folder>) and rerun", file=sys.stderr)
    return 1 if corrupt else 0


PUBLISHED_SUFFIXES = (".png", ".pdf", ".csv", ".md", ".json")


def _publish(args) -> int:
    """Copy the tables, figures and their numbers of finished stage folders into one plain folder
    (``results/paper``), written aside and renamed into place; ``sources.json`` says which
    stage folder each file came from. Names must not clash."""
    import shutil

    out = Path(args.to)
    tmp = out.parent / f".tmp-{out.name}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    sources: dict[str, str] = {}
    for folder in map(Path, args.folders):
        if not (folder / "stage.json").is_file():
            raise FileNotFoundError(f"publish: {folder} is not a finished stage folder (no stage.json)")
        for f in sorted(folder.iterdir()):
            if f.is_file() and f.suffix in PUBLISHED_SUFFIXES and f.name not in ("stage.json", "timings.json"):
                if f.name in sources:
                    raise ValueError(f"publish: {f.name} comes from both {sources[f.name]} and {folder}")
                shutil.copyfile(f, tmp / f.name)
                sources[f.name] = str(folder)
    (tmp / "sources.json").write_text(json.dumps(sources, indent=2, sort_keys=True))
    shutil.rmtree(out, ignore_errors=True)
    os.replace(tmp, out)
    print(out)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="splatrl", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="<stage>|plan")

    def common(sp):
        sp.add_argument("--base", type=Path, default=DEFAULT_BASE, help="base config (default: config/config.yaml)")
        sp.add_argument("--configfile", type=Path, action="append", default=[], help="overlay config (repeatable)")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one value")
        sp.add_argument("--results", type=Path, default=Path("results"), help="results root (default: results)")

    for name, stage in STAGES.items():
        sp = sub.add_parser(name, help=stage.doc)
        common(sp)
        sp.add_argument("--job", help="JSON job spec (how Snakemake calls a stage)")
        sp.add_argument("--no-deps", action="store_true", help="fail instead of running missing upstream stages")
        sp.add_argument("--threads", type=int, default=None, help="torch/OpenMP threads")
        sp.set_defaults(func=_run_stage, stage=name)
    sp = sub.add_parser("plan", help="print every job's content key and folder")
    common(sp)
    sp.set_defaults(func=_plan)
    sp = sub.add_parser("publish", help="copy tables and figures of stage folders into one folder (results/paper)")
    sp.add_argument("folders", nargs="+", help="finished stage folders")
    sp.add_argument("--to", required=True, help="destination folder (replaced)")
    sp.set_defaults(func=_publish)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, FileNotFoundError, StageFileError) as e:
        print(f"splatrl: error: {e}", file=sys.stderr)
        return 2
    except FloatingPointError as e:  # NonFiniteError and the GS loss guard: a diverged stage, named
        print(f"splatrl: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
