"""One job's atomic run: a temporary folder renamed into place with its manifest, stale folders of
dead jobs removed, a scratch folder for checkpoints that survives a failure (:func:`run_spec`)."""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import splatrl
from splatrl.core import numerics
from splatrl.core.io import write_timings
from splatrl.core.stagefiles import STAGE_FILE, manifest, verify_stage_folder
from splatrl.pipeline.keys import source_digest
from splatrl.pipeline.registry import STAGES


TMP_PREFIX = ".tmp-"
SCRATCH_PREFIX = ".ckpt-"


def scratch_path(out: Path) -> Path:
    """The scratch (checkpoint) folder of the job whose output folder is ``out``:
    ``results/<stage>/.ckpt-<key>/``. Unlike the temporary folder it survives a failed or killed
    job, so a rerun can resume; it is removed when the job completes."""
    out = Path(out)
    return out.parent / f"{SCRATCH_PREFIX}{out.name}"


def _tmp_name(key: str) -> str:
    """This process's temporary folder name for ``key``: ``.tmp-<key>-<host>-<pid>``."""
    return f"{TMP_PREFIX}{key}-{socket.gethostname()}-{os.getpid()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def clean_stale_tmp(stage_dir: Path) -> list[Path]:
    """Remove the temporary folders in ``stage_dir`` (``results/<stage>``) left by dead jobs.

    A folder ``.tmp-<key>-<host>-<pid>`` is stale when ``host`` is this machine and no process
    ``pid`` is alive (a job killed by SIGKILL, power loss, ...); folders of other hosts (a shared
    file system) and of running processes are kept. Names of older versions (``.tmp-<key>-<pid>``)
    count as this host's. Returns the removed folders.
    """
    removed = []
    host = socket.gethostname()
    for d in Path(stage_dir).glob(f"{TMP_PREFIX}*"):
        rest = d.name[len(TMP_PREFIX):]
        key, _, owner = rest.partition("-")
        owner_host, _, pid = owner.rpartition("-")
        if not pid.isdigit() or (owner_host and owner_host != host) or int(pid) == os.getpid():
            continue
        if not _pid_alive(int(pid)):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


class _TermAsExit:
    """While active (main thread only), SIGTERM/SIGHUP raise SystemExit, so ``finally`` blocks
    run and a terminated job removes its temporary folder like a failing one."""

    SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s)

    def __enter__(self):
        self.old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self.old[sig] = signal.signal(sig, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        raise SystemExit(128 + signum)

    def __exit__(self, *exc):
        for sig, handler in self.old.items():
            signal.signal(sig, handler)
        return False


def _cpu_s() -> float:
    """User + system CPU seconds of this process (all its threads) and its waited-for children."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def run_spec(spec: dict) -> Path:
    """Run one job from its spec (see :meth:`Job.spec`): fill a temporary folder, rename into place.

    * An existing output folder is kept when :func:`verify_stage_folder` accepts it; an incomplete
      or altered one raises :class:`~splatrl.core.stagefiles.StageFileError` naming the file.
    * Input folders are verified before the stage starts (the error names the file and its stage).
    * Temporary folders of dead jobs of this stage are removed first (:func:`clean_stale_tmp`).
    * A failing, interrupted (Ctrl-C) or terminated (SIGTERM) stage leaves no folder at the key's
      path and removes its temporary folder; after SIGKILL the next run of the stage removes it.
    * The stage's wall time and CPU time (``stage_cpu_s``: user + system of every thread of this
      process and of its waited-for children while the stage ran) go to ``timings.json``;
      ``stage.json`` records stage, key, config, inputs (as ``<stage>/<key>``), source digest and
      the manifest, identical across runs, and ``numerics``: the process's numeric mode, the
      recipe's variables as in force and the kernels torch and numpy report
      (:func:`splatrl.core.numerics.record`; the OpenBLAS variables are the machine's).
    * Under the pinned numeric mode a process that does not compute under the recipe (a variable
      missing, numpy or torch loaded before it) raises :class:`~splatrl.core.numerics.NumericsError`
      before the stage starts, as does a spec planned under another mode than this process's.
    * When another runner finished the same key first, this one's folder is dropped (both are
      the same job) and the finished folder is returned.
    * A stage whose ``run`` takes a ``scratch`` keyword gets the job's scratch folder
      (:func:`scratch_path`, ``results/<stage>/.ckpt-<key>/``) for checkpoints. It is kept when the
      job fails or is killed, so the rerun resumes from it, and removed once the job is complete.
      It is not part of the key and never listed in ``stage.json``.
    """
    stage = STAGES[spec["stage"]]
    out = Path(spec["out"])
    planned = spec.get("numerics")
    if planned is not None and planned != numerics.recipe_id():
        raise numerics.NumericsError(f"stage {stage.name}: the job was planned under numerics {planned!r}, this "
                                     f"process runs {numerics.recipe_id()!r} ({numerics.MODE_VAR}); run both alike")
    in_force = numerics.require(f"stage {stage.name}")
    scratch = scratch_path(out)
    if out.exists():
        verify_stage_folder(out)
        shutil.rmtree(scratch, ignore_errors=True)  # left by a runner that lost the race
        return out
    for role, p in spec["inputs"].items():
        if not Path(p).is_dir():
            raise FileNotFoundError(f"stage {stage.name}: input '{role}' folder {p} does not exist; run that stage first")
        verify_stage_folder(Path(p))
    out.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_tmp(out.parent)
    tmp = out.parent / _tmp_name(out.name)
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    t0, c0 = time.perf_counter(), _cpu_s()
    torch_before = "torch" in sys.modules
    try:
        with _TermAsExit():
            kwargs = {}
            if stage.takes_scratch:
                scratch.mkdir(exist_ok=True)
                kwargs["scratch"] = scratch
            stage.func(spec["cfg"], {r: Path(p) for r, p in spec["inputs"].items()}, tmp, **kwargs)
            if not stage.torch and not torch_before and "torch" in sys.modules:
                raise RuntimeError(f"stage {stage.name} is registered torch-free (torch=False in "
                                   f"splatrl.pipeline.registry) but loaded torch, whose threads the command "
                                   f"then did not set; register it with torch=True")  # fmt: skip
            write_timings(tmp, {"stage_wall_s": time.perf_counter() - t0, "stage_cpu_s": _cpu_s() - c0})
            record = {
                "stage": stage.name,
                "key": spec["key"],
                "cfg": spec["cfg"],
                "inputs": {r: f"{Path(p).parent.name}/{Path(p).name}" for r, p in sorted(spec["inputs"].items())},
                "source_digest": source_digest(stage.module),
                "python": sys.version.split()[0],
                "splatrl": splatrl.__version__,
                "manifest": manifest(tmp),
                "numerics": in_force,
            }
            (tmp / STAGE_FILE).write_text(json.dumps(record, indent=2, sort_keys=True))
            try:
                os.replace(tmp, out)
            except OSError:
                if not out.exists():
                    raise
                # Another runner of the same job finished first (rename onto a non-empty folder
                # fails); its folder holds the same results.
                shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(scratch, ignore_errors=True)  # the job is complete: its checkpoints are spent
    return out
