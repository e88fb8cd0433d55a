"""The pinned numeric recipe: which CPU kernels the numeric libraries may pick, so that a result
does not depend on the x86-64 CPU it was computed on (docs/floats.md).

numpy, torch and the BLAS libraries behind them pick their vectorised kernels at run time from
the CPU's instruction sets; an AVX-512 CPU and an AVX2-only one then sum in other orders and
round differently, and a GS model or a policy trained on one differs in its last bits from the
same training on the other (and from there, after thousands of steps, in its printed digits).
:data:`RECIPE` caps each library at AVX2 + FMA, which every x86-64 CPU of the last ten years
has. The variables are read when a library loads, so :func:`apply` must run before numpy, torch or
open3d is imported: ``import splatrl`` does it (``splatrl/__init__.py``), and so every ``splatrl``
process (the console entry point, each stage job, the benchmarks, the tests' ``conftest.py``) and
every process it starts (they inherit ``os.environ``; the Snakefile's jobs, local or through
``sbatch --export=ALL``) runs under it. This module imports only the standard library.

* ``SPLATRL_NUMERICS=native`` (:data:`MODE_VAR`) turns the pin off: the libraries use this CPU's
  best kernels, faster where AVX-512 pays, and a warning says that results depend on the CPU.
  The mode enters every content key (:func:`recipe_id`), so native and pinned results never share
  a folder.
* Under the pin a value already in the environment that differs from the recipe is replaced,
  with a one-line note on stderr, except the OpenBLAS pair below.
* ``OPENBLAS_CORETYPE`` and ``OPENBLAS_L2_SIZE``: some machines (this project's CI among them)
  set them because older OpenBLAS builds compute wrong results on their processors; the recipe
  leaves both exactly as the machine sets them. Where ``OPENBLAS_CORETYPE`` is unset the recipe
  sets it to ``Haswell`` (OpenBLAS's AVX2 kernels, numpy's BLAS); ``OPENBLAS_L2_SIZE`` it never sets.
"""

from __future__ import annotations

import hashlib
import os
import sys
from typing import MutableMapping

MODE_VAR = "SPLATRL_NUMERICS"
PINNED, NATIVE = "pinned", "native"
MODES = (PINNED, NATIVE)

RECIPE: dict[str, str] = {
    # torch's vectorised ATen kernels (reductions, elementwise, SSIM's and the optimiser's loops).
    "ATEN_CPU_CAPABILITY": "avx2",
    # MKL (torch's CPU GEMM and LAPACK): conditional numerical reproducibility on the AVX2 path.
    "MKL_CBWR": "AVX2",
    # numpy's run-time dispatched loops: every target above AVX2 (numpy 2.x names; X86_V4 is the
    # AVX-512 baseline group, AVX512_ICL/AVX512_SPR the newer ones). numpy ignores a target the
    # CPU lacks, so one value serves every machine.
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
}
"""Variables the pin sets (replacing a different value already in the environment)."""

OPENBLAS_DEFAULTS: dict[str, str] = {"OPENBLAS_CORETYPE": "Haswell"}
"""Variables the pin sets only where the machine leaves them unset."""
MACHINE_VARS = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")
"""Recorded as the machine sets them (stage.json), never replaced."""

LIBRARIES = ("numpy", "torch", "open3d", "scipy")
"""Libraries that read the recipe when they load: imported before :func:`apply`, they run unpinned."""


class NumericsError(RuntimeError):
    """This process does not compute under the numeric mode it should (e.g. numpy was imported
    before the recipe was applied, or the environment lost a variable)."""


def mode(environ: MutableMapping[str, str] | None = None) -> str:
    """``pinned`` (default) or ``native``, from :data:`MODE_VAR`; anything else is an error."""
    env = os.environ if environ is None else environ
    value = env.get(MODE_VAR, PINNED).strip().lower() or PINNED
    if value not in MODES:
        raise NumericsError(f"{MODE_VAR}={env.get(MODE_VAR)!r}: expected one of {', '.join(MODES)}")
    return value


def recipe_id(environ: MutableMapping[str, str] | None = None) -> str:
    """What the content keys hold of the numeric mode: ``native``, or ``pinned-<8 hex>`` of
    :data:`RECIPE` and :data:`OPENBLAS_DEFAULTS` (a change of the recipe changes every key)."""
    if mode(environ) == NATIVE:
        return NATIVE
    blob = repr(sorted(RECIPE.items()) + sorted(OPENBLAS_DEFAULTS.items())).encode()
    return f"{PINNED}-{hashlib.sha256(blob).hexdigest()[:8]}"


_STATE: dict = {"applied": False, "late": [], "notes": [], "before": None}


def apply(environ: MutableMapping[str, str] | None = None, modules=None, stream=None) -> dict:
    """Put the recipe of the current mode into ``environ`` (default ``os.environ``); returns
    :func:`record`. Idempotent; notes (a replaced value, the native warning) go to ``stream``
    (stderr) once per process. Libraries of :data:`LIBRARIES` already in ``modules``
    (``sys.modules``) while a variable had to change are remembered: :func:`require` then fails."""
    env = os.environ if environ is None else environ
    modules = sys.modules if modules is None else modules
    stream = sys.stderr if stream is None else stream
    changed: list[str] = []
    if env is os.environ and _STATE["before"] is None:
        _STATE["before"] = {v: env.get(v) for v in (*RECIPE, *OPENBLAS_DEFAULTS, MODE_VAR)}
    if mode(env) == PINNED:
        for var, value in RECIPE.items():
            old = env.get(var)
            if old != value:
                if old is not None:
                    _note(stream, f"splatrl: numerics pinned: {var}={old!r} replaced by {value!r} "
                                  f"({MODE_VAR}=native keeps it)")
                env[var] = value
                changed.append(var)
        for var, value in OPENBLAS_DEFAULTS.items():
            if var not in env:
                env[var] = value
                changed.append(var)
    else:
        _note(stream, f"splatrl: {MODE_VAR}=native: numpy, torch and MKL use this CPU's own kernels; "
                      "results depend on the CPU and differ from pinned ones")
    late = [m for m in LIBRARIES if m in modules]
    if changed and late and env is os.environ:
        _STATE["late"] = sorted(set(_STATE["late"]) | set(late))
    _STATE["applied"] = True
    return record(env)


def original_environ() -> dict[str, str]:
    """A copy of ``os.environ`` with the variables :func:`apply` set or replaced as they were
    before (for a tool that starts processes under other numeric settings)."""
    env = dict(os.environ)
    for var, value in (_STATE["before"] or {}).items():
        if value is None:
            env.pop(var, None)
        else:
            env[var] = value
    return env


def _note(stream, text: str) -> None:
    if text not in _STATE["notes"]:
        _STATE["notes"].append(text)
        print(text, file=stream, flush=True)


def record(environ: MutableMapping[str, str] | None = None) -> dict:
    """The numeric state of this process as ``stage.json`` records it: mode, recipe id, the
    recipe's and OpenBLAS's variables as in force (None: unset), and the kernels torch and numpy
    report where they are loaded."""
    env = os.environ if environ is None else environ
    names = sorted({*RECIPE, *OPENBLAS_DEFAULTS, *MACHINE_VARS})
    doc = {"mode": mode(env), "recipe": recipe_id(env), "env": {v: env.get(v) for v in names}}
    doc.update(loaded_kernels())
    return doc


def loaded_kernels() -> dict:
    """What the loaded libraries themselves report: torch's CPU capability and numpy's enabled
    dispatch targets (only for a library already imported; this function imports none)."""
    out = {}
    torch = sys.modules.get("torch")
    if torch is not None and hasattr(torch, "backends"):
        out["torch_cpu_capability"] = str(torch.backends.cpu.get_cpu_capability())
    core = sys.modules.get("numpy._core._multiarray_umath") or sys.modules.get("numpy.core._multiarray_umath")
    if core is not None and hasattr(core, "__cpu_dispatch__"):
        out["numpy_dispatch"] = [t for t in core.__cpu_dispatch__ if core.__cpu_features__.get(t)]
    return out


def problems(environ: MutableMapping[str, str] | None = None) -> list[str]:
    """Why this process does not compute under the pin (empty: it does, or the mode is native):
    a recipe variable missing or changed, a library imported before the recipe was applied, or a
    loaded library that reports kernels above AVX2."""
    env = os.environ if environ is None else environ
    if mode(env) == NATIVE:
        return []
    out = [f"{var}={env.get(var)!r}, the recipe needs {value!r}" for var, value in RECIPE.items() if env.get(var) != value]
    out += [f"{var} is unset (the recipe sets {value!r} where the machine does not)"
            for var, value in OPENBLAS_DEFAULTS.items() if var not in env]
    if _STATE["late"]:
        out.append(f"{', '.join(_STATE['late'])} imported before the recipe was applied (import splatrl first)")
    kernels = loaded_kernels()
    cap = kernels.get("torch_cpu_capability")
    if cap is not None and cap.upper() not in ("AVX2", "DEFAULT"):
        out.append(f"torch runs its {cap} kernels (ATEN_CPU_CAPABILITY was not set when torch loaded)")
    above = [t for t in kernels.get("numpy_dispatch", []) if t in RECIPE["NPY_DISABLE_CPU_FEATURES"].split()]
    if above:
        out.append(f"numpy dispatches {' '.join(above)} (NPY_DISABLE_CPU_FEATURES was not set when numpy loaded)")
    return out


def require(what: str = "this process") -> dict:
    """Raise :class:`NumericsError` naming each of :func:`problems`; else return :func:`record`."""
    bad = problems()
    if bad:
        raise NumericsError(f"{what} does not run under the pinned numeric recipe ({MODE_VAR}=pinned): "
                            + "; ".join(bad) + f". Start it through `splatrl` (or import splatrl before numpy "
                            f"and torch), or set {MODE_VAR}=native to run unpinned.")
    return record()
