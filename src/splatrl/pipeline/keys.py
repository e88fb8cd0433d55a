"""Content keys: a job's config slice, the digest of the source it runs, its key; the job graph.

A key is a short SHA-256 of the config values the stage reads, the keys of its input jobs (by
role), :func:`source_digest` of the stage's module and the numeric mode
(:func:`splatrl.core.numerics.recipe_id`: ``pinned-<hash of the recipe>`` or ``native``; see
:mod:`splatrl.pipeline`). The mode is in the key because the same stage computes other bytes under
it: a pinned folder is the same on every x86-64 machine, a native one only on CPUs like the one that
wrote it, so the two must never share a folder (a native run next to a pinned one, or a change of
the recipe, writes new folders instead of mixing them)."""

from __future__ import annotations

import ast
import contextlib
import copy
import hashlib
import json
import re
import textwrap
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import splatrl
from splatrl.config import ConfigError, canonical
from splatrl.core import numerics
from splatrl.pipeline.registry import STAGES, Stage

KEY_LENGTH = 12
SOURCE_SUFFIXES = (".py", ".c", ".h", ".cpp")  # the schema only validates, so it is not here


@dataclass
class Job:
    """One stage instance: its config slice, its input jobs by role, and its content key."""

    stage: str
    cfg: dict
    inputs: dict[str, "Job"] = field(default_factory=dict)
    key: str = ""

    def path(self, results: Path) -> Path:
        return Path(results) / self.stage / self.key

    def spec(self, results: Path) -> dict:
        """What a runner needs: stage, key, config slice, input folders, output folder, and the
        numeric mode the key was computed under (the runner refuses another)."""
        return {
            "stage": self.stage,
            "key": self.key,
            "numerics": numerics.recipe_id(),
            "cfg": self.cfg,
            "inputs": {role: str(j.path(results)) for role, j in self.inputs.items()},
            "out": str(self.path(results)),
        }


def config_value(cfg: dict, dotted: str):
    """The value at dotted key ``dotted`` of ``cfg``; a missing one is a :class:`ConfigError` naming it."""
    cur = cfg
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            raise ConfigError(f"config key '{dotted}' is required by a stage but missing")
        cur = cur[part]
    return cur


def config_slice(stage: Stage, cfg: dict, variant: dict | None = None) -> dict:
    """The part of ``cfg`` a stage (job of ``variant``) reads, nested as in the config (top-level
    names kept), in :func:`splatrl.config.canonical` form: equal numbers have one spelling, hence
    one key."""
    out: dict = {}
    for dotted in stage.reads_for(variant):
        parts = dotted.split(".")
        cur = out
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = config_value(cfg, dotted)
    return canonical(out)  # a deep copy


def _module_file(root: Path, mod: str) -> Path | None:
    """Source file of ``splatrl.<...>`` module ``mod`` (package ``__init__`` or ``.py``), or None."""
    rel = Path(*mod.split(".")[1:]) if "." in mod else Path()
    base = root / rel
    if (base / "__init__.py").exists():
        return base / "__init__.py"
    if base.with_suffix(".py").exists():
        return base.with_suffix(".py")
    return None


def _imports(path: Path) -> frozenset[str]:
    """``splatrl`` modules named by the import statements of ``path`` (anywhere in the file),
    parsed once per file version (path, modification time, size): the stages share most of their
    modules, and parsing them again for every stage made up most of a large plan's time."""
    st = Path(path).stat()
    return _parsed_imports(str(path), st.st_mtime_ns, st.st_size)


# A line that may open an import statement naming ``splatrl`` (at any indentation).
_IMPORT_LINE = re.compile(r"^[ \t]*(?:from[ \t]+splatrl\b|import[ \t][^\n]*\bsplatrl\b)", re.M)


@lru_cache(maxsize=None)
def _parsed_imports(path: str, mtime_ns: int, size: int) -> frozenset[str]:
    """The ``splatrl`` modules of :func:`_imports`. Only the statements that a line of the file
    opens with ``from splatrl`` or ``import ...splatrl`` are parsed (each on its own, continuation
    lines included), not the whole file: the names of a walk over the file's whole syntax tree
    (``tests/test_pipeline.py`` checks it on every source file of the package) in a fraction of the
    time. A line inside a string that reads as such an import counts too: it can add a file to a
    digest, never leave one out."""
    text = Path(path).read_text()
    names: set[str] = set()
    for m in _IMPORT_LINE.finditer(text):
        for node in ast.walk(_statement(text, m.start())):
            if isinstance(node, ast.Import):
                names.update(a.name for a in node.names if a.name.split(".")[0] == "splatrl")
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "splatrl":
                names.add(node.module)
                # ``from splatrl.x import y`` may name submodule x.y
                names.update(f"{node.module}.{a.name}" for a in node.names)
    return frozenset(names)


def _statement(text: str, start: int) -> ast.AST:
    """The syntax tree of the statement that starts at offset ``start`` of ``text`` (dedented; it
    may continue over lines in parentheses or after a backslash); an empty module when that text
    does not parse (a line inside a string that only starts like an import)."""
    depth, end = 0, start
    while end < len(text):
        nl = text.find("\n", end)
        line_end = len(text) if nl < 0 else nl
        code = text[end:line_end].split("#", 1)[0]
        depth += code.count("(") - code.count(")")
        end = line_end + 1
        if depth <= 0 and not code.rstrip().endswith("\\"):
            break
    try:
        return ast.parse(textwrap.dedent(text[start:end]))
    except SyntaxError:
        return ast.Module(body=[], type_ignores=[])


def _in_subpackage(path: Path, pkg_dir: Path) -> bool:
    """True when ``path`` lies in a sub-package of ``pkg_dir`` (a folder with an ``__init__.py``)."""
    d = path.parent
    while d != pkg_dir:
        if (d / "__init__.py").exists():
            return True
        d = d.parent
    return False


@lru_cache(maxsize=None)
def source_files(module: str, root: Path | None = None) -> tuple[Path, ...]:
    """Every source file the stage module ``module`` runs: its transitive ``splatrl`` imports,
    the ``__init__`` of each package on the way, and the non-Python sources (C) in those
    packages' folders outside sub-packages. ``root`` is the ``splatrl`` package folder."""
    root = Path(root or Path(splatrl.__file__).parent)
    if _module_file(root, module) is None:
        raise FileNotFoundError(f"module {module} not found under {root}")
    seen: set[str] = set()
    files: set[Path] = set()
    todo = [module]
    while todo:
        mod = todo.pop()
        if mod in seen:
            continue
        seen.add(mod)
        f = _module_file(root, mod)
        if f is None:  # ``from splatrl.x import name`` where name is not a module
            continue
        files.add(f)
        parts = mod.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parent packages run first
        todo.extend(_imports(f))
    for pkg_init in [f for f in files if f.name == "__init__.py"]:
        pkg = pkg_init.parent
        for extra in pkg.rglob("*"):
            if extra.suffix in SOURCE_SUFFIXES and extra.suffix != ".py" and not _in_subpackage(extra, pkg):
                files.add(extra)
    return tuple(sorted(files))


def source_digest(module: str, root: Path | None = None) -> str:
    """SHA-256 over the relative paths and bytes of :func:`source_files` of ``module``
    (memoised per file list, modification time and size, so planning thousands of jobs reads each
    source once; inside :func:`one_source_state` once per module)."""
    root = Path(root or Path(splatrl.__file__).parent)
    if _FROZEN is not None and (module, root) in _FROZEN:
        return _FROZEN[(module, root)]
    files = source_files(module, root)
    stamp = tuple((str(f), st.st_mtime_ns, st.st_size) for f in files for st in [f.stat()])
    digest = _digest(stamp, root)
    if _FROZEN is not None:
        _FROZEN[(module, root)] = digest
    return digest


_FROZEN: dict | None = None  # module digests of the current :func:`one_source_state` block


@contextlib.contextmanager
def one_source_state():
    """Inside the block each module's :func:`source_digest` is computed once: a plan reads the
    sources as they are when it starts instead of checking every file's modification time again
    for each of its hundreds of jobs (16,000 ``stat`` calls for the 10-seed sweep). Nested blocks
    share the outer one."""
    global _FROZEN
    if _FROZEN is not None:
        yield
        return
    _FROZEN = {}
    try:
        yield
    finally:
        _FROZEN = None


@lru_cache(maxsize=None)
def _digest(stamp: tuple, root: Path) -> str:
    h = hashlib.sha256()
    for name, _, _ in stamp:
        f = Path(name)
        h.update(str(f.relative_to(root)).encode())
        h.update(b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()


def job_key(stage: Stage, cfg_slice: dict, inputs: dict[str, Job]) -> str:
    doc = {
        "stage": stage.name,
        "cfg": cfg_slice,
        "inputs": {role: j.key for role, j in sorted(inputs.items())},
        "source": source_digest(stage.module),
        "numerics": numerics.recipe_id(),
    }
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:KEY_LENGTH]


def make_job(stage_name: str, cfg: dict, variant: dict | None = None, **inputs: Job) -> Job:
    """A job of ``stage_name`` reading ``cfg`` with the given input jobs (by role).

    ``variant`` holds what tells repeated jobs of one stage apart (e.g. ``{"kind": "coverage"}`` of
    ``train_policy``); it enters the config slice as ``cfg["variant"]`` and so the key.
    """
    stage = STAGES[stage_name]
    missing = set(stage.inputs) - set(inputs)
    extra = {r for r in inputs if not stage.allows(r)}
    if missing or extra:
        raise ValueError(
            f"stage {stage_name}: inputs {sorted(inputs)} do not match roles {list(stage.inputs)}"
            f" (optional {list(stage.optional)})"
        )
    sl = config_slice(stage, cfg, variant)
    if variant:
        sl["variant"] = copy.deepcopy(variant)
    return Job(stage_name, sl, dict(inputs), job_key(stage, sl, inputs))


def all_jobs(jobs: dict[str, Job]) -> dict[tuple[str, str], Job]:
    """Every job reachable from ``jobs`` (inputs included), by (stage, key)."""
    out: dict[tuple[str, str], Job] = {}
    stack = list(jobs.values())
    while stack:
        j = stack.pop()
        if (j.stage, j.key) not in out:
            out[(j.stage, j.key)] = j
            stack.extend(j.inputs.values())
    return out


def ordered(job: Job) -> list[Job]:
    """``job`` and its upstream jobs in dependency order (each once)."""
    seen: dict[tuple[str, str], Job] = {}

    def visit(j: Job):
        for dep in j.inputs.values():
            visit(dep)
        seen.setdefault((j.stage, j.key), j)

    visit(job)
    return list(seen.values())


def damaged_folders(jobs, results: Path, deep: bool = False) -> list[tuple[Path, str]]:
    """(folder, state) of every job in ``jobs`` whose folder exists but is not a complete stage
    folder (:func:`splatrl.core.stagefiles.stage_state`; ``deep=False`` compares sizes only, fast
    enough for every Snakemake start)."""
    from splatrl.core.stagefiles import stage_state

    out = []
    for job in jobs:
        path = job.path(results)
        if path.exists():
            state = stage_state(path, deep)
            if state != "complete":
                out.append((path, state))
    return out


