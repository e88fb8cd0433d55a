"""Content-hashed stages: the stage registry, job keys, the plan of one experiment, atomic runs.

A stage's output folder is ``results/<stage>/<key>/``. The key is a short SHA-256 of

  (a) the config values the stage reads (``Stage.reads``: top-level sections or dotted keys),
  (b) the keys of its input jobs (by role), and
  (c) a digest of the source files of the package modules it runs (``Stage.modules``),

so changing a value reruns exactly the stages that read it and those below, and setting it back
finds the old folder again. Snakemake (``workflow/rules/common.smk``) and the ``splatrl`` CLI both
call :func:`plan`, so they always agree on paths. A job runs into a hidden temporary folder that is
renamed into place only when the stage function returns: a folder at a key's path is complete.
"""

from __future__ import annotations

import copy
import hashlib
import importlib
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import splatrl

KEY_LENGTH = 12
SOURCE_SUFFIXES = (".py", ".c", ".h", ".cpp", ".yaml")


@dataclass(frozen=True)
class Stage:
    """One step of the experiment."""

    name: str
    func: str
    """``module:function`` with signature ``f(cfg: dict, inputs: dict[str, Path], out: Path)``."""
    reads: tuple[str, ...]
    """Config sections or dotted keys the stage reads; only these enter its key."""
    inputs: tuple[str, ...]
    """Input roles, each filled by an upstream job (usually named after the upstream stage)."""
    modules: tuple[str, ...]
    """Package modules (``splatrl.x``) whose source files enter the key."""
    doc: str = ""


STAGES: dict[str, Stage] = {
    s.name: s
    for s in [
        Stage(
            "target",
            "splatrl.target:run_target",
            reads=("target",),
            inputs=(),
            modules=("splatrl.target",),
            doc="procedural spacecraft mesh, part labels, materials, characteristic span D",
        ),
        Stage(
            "dataset",
            "splatrl.render.dataset:run_dataset",
            reads=("dataset", "orbit", "render", "seed"),
            inputs=("target",),
            modules=("splatrl.render", "splatrl.orbit", "splatrl.plots.dataset"),
            doc="ground-truth training images (withheld cone) and the fixed evaluation set",
        ),
        Stage(
            "coarse_gs",
            "splatrl.gs.stage:run_coarse_gs",
            reads=("gs", "seed"),
            inputs=("dataset",),
            modules=("splatrl.gs", "splatrl.plots.gs"),
            doc="coarse Gaussian-splatting model trained on the withheld-cone dataset",
        ),
        Stage(
            "psnr_grid",
            "splatrl.reward.stage:run_psnr_grid",
            reads=("psnr_grid", "render"),
            inputs=("gs", "target", "dataset"),
            modules=("splatrl.reward", "splatrl.render", "splatrl.gs"),
            doc="PSNR and reward of a GS model over Sun contexts x view directions",
        ),
        Stage(
            "reward_model",
            "splatrl.reward.stage:run_reward_model",
            reads=("reward_model", "seed"),
            inputs=("psnr_grid",),
            modules=("splatrl.reward", "splatrl.plots.reward"),
            doc="Sun-conditioned degree-4 SH reward model, fit report, polar heatmaps",
        ),
    ]
}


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
        """What a runner needs: stage, key, config slice, input folders, output folder."""
        return {
            "stage": self.stage,
            "key": self.key,
            "cfg": self.cfg,
            "inputs": {role: str(j.path(results)) for role, j in self.inputs.items()},
            "out": str(self.path(results)),
        }


def _get(cfg: dict, dotted: str):
    cur = cfg
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            raise KeyError(f"config key '{dotted}' is required by a stage but missing")
        cur = cur[part]
    return cur


def config_slice(stage: Stage, cfg: dict) -> dict:
    """The part of ``cfg`` a stage reads, nested as in the config (top-level names kept)."""
    out: dict = {}
    for dotted in stage.reads:
        parts = dotted.split(".")
        cur = out
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = copy.deepcopy(_get(cfg, dotted))
    return out


@lru_cache(maxsize=None)
def source_digest(modules: tuple[str, ...]) -> str:
    """SHA-256 over the source files (path + bytes) of the given package modules."""
    root = Path(splatrl.__file__).parent
    h = hashlib.sha256()
    for mod in sorted(modules):
        if not mod.startswith("splatrl."):
            raise ValueError(f"module {mod!r} is not part of the splatrl package")
        rel = Path(*mod.split(".")[1:])
        base = root / rel
        if base.is_dir():
            files = sorted(p for p in base.rglob("*") if p.suffix in SOURCE_SUFFIXES and "__pycache__" not in p.parts)
        elif base.with_suffix(".py").exists():
            files = [base.with_suffix(".py")]
        else:
            raise FileNotFoundError(f"module {mod} not found under {root}")
        for f in files:
            h.update(str(f.relative_to(root)).encode())
            h.update(b"\0")
            h.update(f.read_bytes())
    return h.hexdigest()


def job_key(stage: Stage, cfg_slice: dict, inputs: dict[str, Job]) -> str:
    doc = {
        "stage": stage.name,
        "cfg": cfg_slice,
        "inputs": {role: j.key for role, j in sorted(inputs.items())},
        "source": source_digest(stage.modules),
    }
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:KEY_LENGTH]


def make_job(stage_name: str, cfg: dict, **inputs: Job) -> Job:
    """A job of ``stage_name`` reading ``cfg`` with the given input jobs (by role)."""
    stage = STAGES[stage_name]
    missing = set(stage.inputs) - set(inputs)
    extra = set(inputs) - set(stage.inputs)
    if missing or extra:
        raise ValueError(f"stage {stage_name}: inputs {sorted(inputs)} do not match roles {list(stage.inputs)}")
    sl = config_slice(stage, cfg)
    return Job(stage_name, sl, dict(inputs), job_key(stage, sl, inputs))


def plan(cfg: dict) -> dict[str, Job]:
    """The experiment's jobs by name (a name is a stage, or stage + variant for repeated stages)."""
    jobs: dict[str, Job] = {}
    jobs["target"] = make_job("target", cfg)
    jobs["dataset"] = make_job("dataset", cfg, target=jobs["target"])
    jobs["coarse_gs"] = make_job("coarse_gs", cfg, dataset=jobs["dataset"])
    jobs["psnr_grid"] = make_job(
        "psnr_grid", cfg, gs=jobs["coarse_gs"], target=jobs["target"], dataset=jobs["dataset"]
    )
    jobs["reward_model"] = make_job("reward_model", cfg, psnr_grid=jobs["psnr_grid"])
    return jobs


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


def resolve(func: str):
    mod, name = func.split(":")
    return getattr(importlib.import_module(mod), name)


def run_spec(spec: dict) -> Path:
    """Run one job from its spec (see :meth:`Job.spec`): fill a temporary folder, rename into place.

    An existing output folder is left untouched (it is complete by construction). A failing stage
    leaves no folder at the key's path; its partial temporary folder is removed.
    """
    stage = STAGES[spec["stage"]]
    out = Path(spec["out"])
    if out.exists():
        return out
    for role, p in spec["inputs"].items():
        if not Path(p).is_dir():
            raise FileNotFoundError(f"stage {stage.name}: input '{role}' folder {p} does not exist; run that stage first")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".tmp-{out.name}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    t0 = time.time()
    try:
        resolve(stage.func)(spec["cfg"], {r: Path(p) for r, p in spec["inputs"].items()}, tmp)
        (tmp / "stage.json").write_text(
            json.dumps(
                {
                    "stage": stage.name,
                    "key": spec["key"],
                    "cfg": spec["cfg"],
                    "inputs": spec["inputs"],
                    "source_digest": source_digest(stage.modules),
                    "wall_s": round(time.time() - t0, 3),
                    "python": sys.version.split()[0],
                    "splatrl": splatrl.__version__,
                },
                indent=2,
            )
        )
        if out.exists():  # another runner finished the same key meanwhile; both are identical
            shutil.rmtree(tmp)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
