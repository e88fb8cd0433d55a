"""What a complete stage folder holds, and errors that name a stage's file.

A stage writes ``results/<stage>/<key>/``; its ``stage.json`` records a manifest (every file's
relative name, size and SHA-256, except ``stage.json`` itself and ``timings.json``).
:func:`verify_stage_folder` checks a folder against it, so a folder that is empty, incomplete or
altered after the stage finished is detected where it is read. :func:`stage_file_error` builds the
error a loader raises for a missing, truncated or mis-shaped file: it names the file, what was
expected, the stage (and folder) that produced it, and how to recover.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

from splatrl.core.io import TIMINGS_FILE

STAGE_FILE = "stage.json"
UNMANIFESTED = (STAGE_FILE, TIMINGS_FILE)
"""Files of a stage folder outside the manifest: the record itself and the run's timings."""
METRICS_FILE = "metrics.json"
"""The numbers a stage reports (every stage but ``target``, ``dataset``, ``table1``, ``figures``
and ``mechanism`` writes one; later stages read those of rollouts, controls, GS models and meshes)."""
TABLE1_FILE = "table1.csv"
"""Table 1 of stage ``table1`` (:func:`splatrl.recon.table.build_table1`), here because the seed
statistics (:mod:`splatrl.stats.seeds`) read it from a layer that cannot import :mod:`splatrl.recon`."""
CAPTURE_SETS_FILE = "capture_sets.csv"
"""Per capture set of stage ``table1``: :func:`splatrl.rl.captures.compare_capture_sets`'s summary
(read again by the sweep's capture-set statistics, :mod:`splatrl.stats.captures`)."""
MECHANISM_FILE = "mechanism.json"
"""The numbers of stage ``mechanism`` (:func:`splatrl.stats.mechanism.mechanism_numbers`), here
because the sensitivity statistics and the study records read them without the ray tracer."""
KEY_RE = re.compile(r"^(?:\.tmp-)?([0-9a-f]{12})(?:-.*)?$")


class StageFileError(ValueError):
    """A file of a stage folder is missing, truncated, mis-shaped or not what its stage wrote."""

    def __init__(self, message: str, path: Path | None = None, stage: str | None = None):
        super().__init__(message)
        self.path = path
        self.stage = stage


class MissingStageFileError(StageFileError, FileNotFoundError):
    """A file a stage should have written does not exist."""


def stage_folder(path: Path) -> tuple[str | None, Path | None]:
    """(stage name, stage folder) of a file or folder inside ``results/<stage>/<key>/``.

    The nearest enclosing folder with a ``stage.json`` gives its recorded stage; otherwise the
    nearest folder named like a key (12 hex digits, or a job's ``.tmp-<key>-...`` folder) gives the
    name of its parent. ``(None, None)`` when ``path`` lies in no stage folder.
    """
    path = Path(path)
    for d in [path, *path.parents]:
        record = d / STAGE_FILE
        if record.is_file():
            try:
                return str(json.loads(record.read_text())["stage"]), d
            except (ValueError, KeyError, TypeError, OSError):
                pass
        if KEY_RE.match(d.name) and d.parent.name:
            return d.parent.name, d
    return None, None


def stage_file_error(path: Path, expected: str, cause: BaseException | str | None = None) -> StageFileError:
    """The error for a stage file that is missing or not what was ``expected``.

    Names ``path``, what was expected, what went wrong (``cause``) and the stage that produced the
    file, read from the enclosing stage folder (see :func:`stage_folder`), with the recovery: remove
    the folder and rerun. Returns a :class:`MissingStageFileError` (a FileNotFoundError) when the
    file does not exist; the caller raises it (``raise stage_file_error(...) from e``).
    """
    path = Path(path)
    stage, folder = stage_folder(path)
    what = "does not exist" if not path.exists() else f"is not {expected}"
    because = f" ({type(cause).__name__}: {cause})" if isinstance(cause, BaseException) else (f" ({cause})" if cause else "")
    if stage:
        origin = (f"; it is an output of stage '{stage}' ({folder}): remove that folder (rm -r {folder}) "
                  f"and rerun the stage (`splatrl {stage}` or Snakemake) to make it again")
    else:
        origin = ""
    expect = f" (expected {expected})" if not path.exists() else ""
    cls = MissingStageFileError if not path.exists() else StageFileError
    return cls(f"{path} {what}{expect}{because}{origin}", path, stage)


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _listed(folder: Path):
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_file() and rel not in UNMANIFESTED and not p.name.startswith(".snakemake"):
            yield rel, p


def manifest(folder: Path) -> dict[str, dict]:
    """``{relative name: {"size": bytes, "sha256": hex}}`` of every file in ``folder`` (sorted),
    except :data:`UNMANIFESTED` and Snakemake's ``.snakemake*`` markers."""
    return {rel: {"size": p.stat().st_size, "sha256": file_digest(p)} for rel, p in _listed(Path(folder))}


def verify_stage_folder(path: Path, deep: bool = True) -> dict:
    """Check that ``path`` is a complete, unaltered stage folder; return its ``stage.json`` record.

    Raises :class:`StageFileError` naming the first problem: no folder, no (or an unreadable)
    ``stage.json`` (the folder is incomplete: a stage folder only appears once its stage
    finished), a file of the manifest missing, of another size, or (``deep``) with other bytes.
    Files that are not in the manifest are ignored.
    """
    path = Path(path)
    record = path / STAGE_FILE
    if not path.is_dir():
        raise stage_file_error(path, "a stage folder")
    if not record.is_file():
        raise stage_file_error(record, "the record of a finished stage", "the folder is incomplete")
    try:
        doc = json.loads(record.read_text())
        files = doc["manifest"]
        if not isinstance(files, dict):
            raise TypeError("manifest is not a mapping")
    except (ValueError, KeyError, TypeError) as e:
        raise stage_file_error(record, "a stage record (JSON with a manifest)", e) from e
    for rel, meta in files.items():
        f = path / rel
        if not f.is_file():
            raise stage_file_error(f, f"a file of {meta['size']} bytes listed in {record}")
        size = f.stat().st_size
        if size != meta["size"]:
            raise stage_file_error(f, f"the {meta['size']}-byte file listed in {record}", f"it has {size} bytes")
        if deep and file_digest(f) != meta["sha256"]:
            raise stage_file_error(f, f"the file listed in {record}", "its SHA-256 differs: altered after the stage")
    return doc


def stage_state(path: Path, deep: bool = True) -> str:
    """``"complete"``, ``"missing"`` or ``"corrupt: <file>"`` for a job's folder (``splatrl plan``)."""
    path = Path(path)
    if not path.exists():
        return "missing"
    try:
        verify_stage_folder(path, deep)
    except StageFileError as e:
        bad = e.path if e.path is not None else path
        try:
            bad = bad.relative_to(path)
        except ValueError:
            pass
        return f"corrupt: {bad}"
    return "complete"


def read_stage_json(path: Path, expected: str, keys: tuple[str, ...] = ()) -> dict:
    """Read a JSON file of a stage folder; a missing or unreadable file, or one without ``keys``,
    raises :func:`stage_file_error` (naming ``expected`` and the producing stage)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise stage_file_error(path, expected, e) from e
    missing = [k for k in keys if not isinstance(doc, dict) or k not in doc]
    if missing:
        raise stage_file_error(path, expected, f"no key(s) {missing}")
    return doc
