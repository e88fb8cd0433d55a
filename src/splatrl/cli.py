"""``splatrl`` command line: one subcommand per pipeline stage, plus ``plan``.

Standalone use (no Snakemake)::

    splatrl dataset                                   # default config, runs missing upstream stages
    splatrl coarse_gs --configfile config/tiny.yaml   # overlays merge onto config/config.yaml
    splatrl refine --variant splatrl_31               # one job of a multi-job stage (its upstream too)
    splatrl refine -n                                 # every refine job (no job is named 'refine'): list, run nothing
    splatrl dataset --set dataset.withheld_fraction=0
    splatrl plan                                      # every job's key and folder

Snakemake's rules call ``splatrl <stage> --job '<json spec>'`` with the job computed by the same
:func:`splatrl.pipeline.plan`, so both ways write the same folders.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
from pathlib import Path

import yaml

from splatrl.config import DEFAULT_CONFIG_PATH, ConfigError, deep_update
from splatrl.core.numerics import NumericsError
from splatrl.core.stagefiles import STAGE_FILE, UNMANIFESTED, StageFileError, stage_state
from splatrl.pipeline import STAGES, load_config, ordered, plan, run_spec

DEFAULT_BASE = DEFAULT_CONFIG_PATH  # config/config.yaml, found from the package (not the working directory)
_JOB_DONE = False  # set once a ``--job`` stage job has completed (its folder in place): see :func:`entry`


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
    """torch's (and so the C kernels') threads: ``n``, at most the CPUs this process may run on (a
    cluster allocation's, or fewer than the machine's under a CPU mask)."""
    if n:
        import torch

        torch.set_num_threads(min(n, len(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else n)


def stage_jobs(jobs: dict, stage: str) -> dict:
    """The jobs of ``stage`` in a plan, by job name (``psnr_grid``, ``psnr_grid_splatrl_31``, ...)."""
    return {name: job for name, job in jobs.items() if job.stage == stage}


def select_jobs(jobs: dict, stage: str, variant: str | None) -> list:
    """The job(s) ``splatrl <stage> [--variant V]`` builds, as Snakemake's target of the same name:
    without a variant, the job named ``<stage>`` where there is one (``psnr_grid``,
    ``reward_model``: the coarse model's), else every job of the stage (``refine``, ``rollout``,
    ...); with one, the job named ``V`` or ``<stage>_V`` ('-' read as '_', so ``splatrl-31`` and
    ``splatrl_31`` both work). Raises ConfigError listing the stage's job names otherwise."""
    mine = stage_jobs(jobs, stage)
    if not mine:
        raise ConfigError(f"stage {stage!r} has no job in this configuration's plan")
    if variant is None:
        return [mine[stage]] if stage in mine else list(mine.values())
    v = variant.replace("-", "_")
    for name in (v, f"{stage}_{v}"):
        if name in mine:
            return [mine[name]]
    raise ConfigError(f"stage {stage!r} has no job {variant!r}; its jobs: {', '.join(sorted(mine))} "
                      f"(--variant takes a job name or the part after '{stage}_')")  # fmt: skip


def _imports_without_gc(stage: str, threads: int | None) -> None:
    """torch's threads (:func:`_threads`) and the stage's module imported with Python's cyclic
    garbage collector off, then every object they made frozen out of its reach (``gc.freeze``)
    and the collector on again. Importing torch and the rest creates some million long-lived
    objects, and the full collections that their allocation triggers, each walking all of them,
    cost about a second of a job's CPU (``benchmarks/job_overhead.py``); frozen, they are not walked
    again by the collections the stage itself triggers. Modules carry no garbage cycles worth
    collecting, and no result depends on when the collector runs."""
    gc.disable()
    try:
        if STAGES[stage].torch:  # a torch-free stage (the registry's ``torch=False``) is spared its import
            _threads(threads)
        STAGES[stage].func  # noqa: B018  (imports the stage's module)
    finally:
        gc.freeze()
        gc.enable()


def _run_stage(args) -> int:
    global _JOB_DONE
    if args.job:
        spec = json.loads(args.job)
        if spec.get("stage") != args.stage:
            raise ConfigError(f"--job is for stage {spec.get('stage')!r}, not {args.stage!r}")
        _imports_without_gc(args.stage, args.threads)
        print(run_spec(spec))
        _JOB_DONE = True
        return 0
    _threads(args.threads)
    cfg = load_config([args.base, *args.configfile], _parse_set(args.set))
    jobs = plan(cfg)
    chosen = select_jobs(jobs, args.stage, args.variant)
    todo: dict = {}
    for target in chosen:
        for job in [target] if args.no_deps else ordered(target):
            todo.setdefault((job.stage, job.key), job)
    names = {(j.stage, j.key): n for n, j in jobs.items()}
    for job in todo.values():
        path = job.path(args.results)
        name = names.get((job.stage, job.key), job.stage)
        if args.dry_run:
            print(f"{name:28s} {job.key}  {path}  [{stage_state(path)}]")
            continue
        if path.exists():
            run_spec(job.spec(args.results))  # verifies the folder: StageFileError if corrupt
            print(f"[{name}] {path} (complete)")
            continue
        print(f"[{name}] running -> {path}", flush=True)
        run_spec(job.spec(args.results))
    if not args.dry_run:
        for target in chosen:
            print(target.path(args.results))
    return 0


def _plan(args) -> int:
    """Print every job with its state: complete, missing, or corrupt: <file> (checked against the
    manifest in the folder's stage.json). Exit status 1 when a folder is corrupt."""
    cfg = load_config([args.base, *args.configfile], _parse_set(args.set))
    if args.dot:
        from splatrl.pipeline.plan import plan_dot

        sys.stdout.write(plan_dot(plan(cfg)))
        return 0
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
SOURCES_FILE = "sources.json"  # in a published folder: which stage folder each file came from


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
        if not (folder / STAGE_FILE).is_file():
            raise FileNotFoundError(f"publish: {folder} is not a finished stage folder (no {STAGE_FILE})")
        for f in sorted(folder.iterdir()):
            if f.is_file() and f.suffix in PUBLISHED_SUFFIXES and f.name not in UNMANIFESTED:
                if f.name in sources:
                    raise ValueError(f"publish: {f.name} comes from both {sources[f.name]} and {folder}")
                shutil.copyfile(f, tmp / f.name)
                sources[f.name] = str(folder)
    (tmp / SOURCES_FILE).write_text(json.dumps(sources, indent=2, sort_keys=True))
    shutil.rmtree(out, ignore_errors=True)
    os.replace(tmp, out)
    print(out)
    return 0


def _record(args) -> int:
    """Record a study into the repository (splatrl.record): its finished inputs, its summary once
    finished, the merged config and RECORD.json."""
    from splatrl.record import record_study

    paths = [args.base, *args.configfile]
    cfg = load_config(paths, _parse_set(args.set))
    command = "splatrl record " + " ".join([args.kind, *[f"--configfile {p}" for p in args.configfile],
                                            *[f"--set {x}" for x in args.set]])  # fmt: skip
    doc = record_study(args.kind, cfg, plan(cfg), args.results, args.to, command)
    print(f"record {args.to}: {len(doc['roles'])} input folder(s) recorded, {len(doc['missing'])} still missing"
          + (", summary recorded" if doc["summary"] else ", no summary yet") + f" (commit {doc['commit'][:10]})")
    return 0


def _record_check(args) -> int:
    """Recompute each record's summary from its recorded inputs with the current code: report (or
    with --rewrite, replace) a recorded summary that differs."""
    import tempfile

    from splatrl.record import (INTERIM_DIR, SUMMARY_DIR, check, read_record, refresh_interim, replace_folder,
                                resummarise, summary_files)  # fmt: skip

    bad = 0
    for dest in map(Path, args.records):
        diffs = check(dest)
        if diffs and args.rewrite and refresh_interim(dest):
            print(f"{dest}: interim plan and summary rewritten by the current code")
            diffs = check(dest)
        if diffs and args.rewrite:
            folder = SUMMARY_DIR if read_record(dest)["summary"] else INTERIM_DIR
            with tempfile.TemporaryDirectory() as tmp:
                fresh = resummarise(dest, Path(tmp) / folder, interim=folder == INTERIM_DIR)
                replace_folder(dest / folder, summary_files(fresh))  # what splatrl record keeps of a summary
            print(f"{dest}: {folder} rewritten by the current code ({len(diffs)} file(s) had changed)")
            continue
        bad += bool(diffs)
        print(f"{dest}: " + ("the recorded summary matches the current code" if not diffs else "; ".join(diffs)))
    return 1 if bad else 0


def _manifest(args) -> int:
    """``write``: list every stage folder of the config's plan (key, manifest digest, each file's
    SHA-256) into a file; ``check``: compare the folders under --results with such a list, naming
    each folder and file that differs or is missing (exit status 1 on any difference)."""
    from splatrl.record import check_folders, folder_list

    cfg = load_config([args.base, *args.configfile], _parse_set(args.set))
    jobs = plan(cfg)
    if args.action == "write":
        command = "splatrl manifest write " + " ".join([f"--to {args.to}", *[f"--configfile {p}" for p in args.configfile],
                                                        *[f"--set {x}" for x in args.set]])  # fmt: skip
        doc = folder_list(jobs, args.results, command)
        args.to.parent.mkdir(parents=True, exist_ok=True)
        args.to.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
        print(f"{args.to}: {len(doc['folders'])} stage folder(s) of {args.results} (numerics {doc['numerics']})")
        return 0
    doc = json.loads(args.list.read_text())
    diffs = check_folders(doc, args.results, jobs)
    for line in diffs:
        print(line)
    n = len(doc["folders"])
    print(f"{args.list}: " + (f"all {n} stage folders of {args.results} match" if not diffs
                              else f"{len(diffs)} of {n} recorded stage folder(s) differ or are missing"))
    return 1 if diffs else 0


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
        sp.add_argument("--variant", metavar="NAME", help="one job of the stage: its job name or the part after "
                        f"'{name}_' (e.g. refine --variant splatrl_31); default: the job named '{name}' if there "
                        "is one, else every job of the stage")
        sp.add_argument("--no-deps", action="store_true", help="fail instead of running missing upstream stages")
        sp.add_argument("--dry-run", "-n", action="store_true", help="list the jobs it would build and their state")
        sp.add_argument("--threads", type=int, default=None, help="torch/OpenMP threads")
        sp.set_defaults(func=_run_stage, stage=name)
    sp = sub.add_parser("plan", help="print every job's content key and folder")
    common(sp)
    sp.add_argument("--dot", action="store_true", help="print the job graph (Graphviz DOT) with every job's name instead")
    sp.set_defaults(func=_plan)
    sp = sub.add_parser("record", help="record a study's finished inputs and summary into a folder (docs/results/<study>)")
    common(sp)
    sp.add_argument("kind", choices=["sweep", "sensitivity"], help="which summary job's inputs to record")
    sp.add_argument("--to", type=Path, required=True, help="the record folder (docs/results/<study>)")
    sp.set_defaults(func=_record)
    sp = sub.add_parser("record-check", help="recompute recorded summaries from their recorded inputs and compare")
    sp.add_argument("records", nargs="+", help="record folders")
    sp.add_argument("--rewrite", action="store_true", help="replace a differing summary by the recomputed one")
    sp.set_defaults(func=_record_check)
    sp = sub.add_parser("manifest", help="write a run's list of stage folders (keys, file digests), or check a run against one")
    msub = sp.add_subparsers(dest="action", required=True)
    mp = msub.add_parser("write", help="list every stage folder of the plan with its manifest digests")
    common(mp)
    mp.add_argument("--to", type=Path, required=True, help="the list to write (e.g. docs/results/default/folders.json)")
    mp.set_defaults(func=_manifest)
    mp = msub.add_parser("check", help="compare the stage folders under --results with a list; exit 1 on a difference")
    common(mp)
    mp.add_argument("list", type=Path, help="a list written by `splatrl manifest write`")
    mp.set_defaults(func=_manifest)
    sp = sub.add_parser("publish", help="copy tables and figures of stage folders into one folder (results/paper)")
    sp.add_argument("folders", nargs="+", help="finished stage folders")
    sp.add_argument("--to", required=True, help="destination folder (replaced)")
    sp.set_defaults(func=_publish)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, FileNotFoundError, StageFileError, NumericsError) as e:
        print(f"splatrl: error: {e}", file=sys.stderr)
        return 2
    except FloatingPointError as e:  # NonFiniteError and the GS loss guard: a diverged stage, named
        print(f"splatrl: error: {e}", file=sys.stderr)
        return 1


def entry() -> None:
    """The ``splatrl`` command (and ``python -m splatrl.cli``): :func:`main`, then exit with its status.

    After a stage job that completed (``--job``: its folder renamed into place with the manifest of
    every file in it), the process ends at once: stdout, stderr and logging are flushed and
    ``os._exit`` skips the interpreter's teardown. Finalising torch, open3d and the rest costs
    about a second of CPU per job (``benchmarks/job_overhead.py``), and Snakemake runs 46 to 57 jobs
    of the default config; nothing a job writes waits for the teardown (a file finished after the
    manifest would make the folder fail its check). Every other use of the command, a failing job
    included, exits normally.
    """
    code = main()
    if code == 0 and _JOB_DONE:
        import logging

        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    sys.exit(code)


if __name__ == "__main__":
    entry()
