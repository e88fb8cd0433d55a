"""The pinned numeric recipe (splatrl.core.numerics) reaches every process and holds: it is in
force in this test process, in a stage process started bare, in ``stage.json`` and in the keys; a
process that runs a stage without it fails; and a short GS and PPO training give the same bytes
"on a lesser CPU" under it, where without it they do not.

What no test on one machine can show: a real AVX2-only CPU (here one is only emulated, by each
library's own cap on its dispatch: :data:`LESSER` of ``benchmarks/numerics.py``; a real one may
differ in other ways, e.g. in the kernels a library picks by cache size or core count), an Intel
CPU against this AMD one (MKL takes vendor-specific paths; ``MKL_CBWR=AVX2`` is documented to give
one result on Intel CPUs with AVX2 only), OpenBLAS's kernel choice on a machine that leaves
``OPENBLAS_CORETYPE`` unset (this machine and CI set it to Haswell: the recipe's own default is
never exercised here), other builds of the libraries (environment.lock pins them) and GPUs.
"""

import importlib.util
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from splatrl.core import numerics
from splatrl.core.numerics import MODE_VAR, RECIPE, NumericsError
from splatrl.core.stagefiles import STAGE_FILE
from splatrl.pipeline import load_config, plan
from splatrl.pipeline.runner import run_spec

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_numerics", ROOT / "benchmarks" / "numerics.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _bare_env(**extra) -> dict:
    """This machine's environment without the recipe (as a user's shell gives it), plus ``extra``."""
    env = numerics.original_environ()
    for var in (*RECIPE, MODE_VAR):
        env.pop(var, None)
    env.update(extra)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    return env


@pytest.fixture(scope="module")
def target_job():
    return plan(load_config([ROOT / "config" / "config.yaml"]))["target"]


def test_this_test_process_computes_under_the_pin():
    import numpy  # noqa: F401
    import torch

    assert numerics.problems() == []
    assert torch.backends.cpu.get_cpu_capability() in ("AVX2", "DEFAULT")
    rec = numerics.record()
    assert rec["mode"] == "pinned" and all(rec["env"][k] == v for k, v in RECIPE.items())
    assert not set(rec["numpy_dispatch"]) & set(RECIPE["NPY_DISABLE_CPU_FEATURES"].split())


def test_apply_replaces_conflicts_with_a_note_and_keeps_the_machines_openblas():
    env = {"ATEN_CPU_CAPABILITY": "avx512", "OPENBLAS_CORETYPE": "Zen", "OPENBLAS_L2_SIZE": "1024"}
    err = io.StringIO()
    numerics.apply(env, modules={}, stream=err)
    assert {k: env[k] for k in RECIPE} == RECIPE
    assert env["OPENBLAS_CORETYPE"] == "Zen" and env["OPENBLAS_L2_SIZE"] == "1024"
    assert "ATEN_CPU_CAPABILITY='avx512' replaced by 'avx2'" in err.getvalue()
    bare: dict = {}
    numerics.apply(bare, modules={}, stream=io.StringIO())
    assert bare["OPENBLAS_CORETYPE"] == "Haswell" and "OPENBLAS_L2_SIZE" not in bare  # where the machine sets none


def test_native_mode_leaves_the_environment_and_warns():
    env = {MODE_VAR: "native", "ATEN_CPU_CAPABILITY": "avx512"}
    err = io.StringIO()
    doc = numerics.apply(env, modules={}, stream=err)
    assert env == {MODE_VAR: "native", "ATEN_CPU_CAPABILITY": "avx512"} and doc["mode"] == "native"
    assert "results depend on the CPU" in err.getvalue() or "results depend on the CPU" in "".join(numerics._STATE["notes"])
    assert numerics.problems(env) == []
    with pytest.raises(NumericsError, match="expected one of pinned, native"):
        numerics.mode({MODE_VAR: "fast"})


def test_the_numeric_mode_is_part_of_every_key(monkeypatch):
    cfg = load_config([ROOT / "config" / "config.yaml"])
    pinned = {n: j.key for n, j in plan(cfg).items()}
    monkeypatch.setenv(MODE_VAR, "native")
    native = {n: j.key for n, j in plan(cfg).items()}
    assert numerics.recipe_id() == "native"
    assert all(pinned[n] != native[n] for n in pinned)


def test_run_spec_refuses_a_process_without_the_recipe(target_job, tmp_path, monkeypatch):
    spec = target_job.spec(tmp_path)
    monkeypatch.delenv("MKL_CBWR")
    with pytest.raises(NumericsError, match="MKL_CBWR=None, the recipe needs 'AVX2'"):
        run_spec(spec)
    monkeypatch.setenv("MKL_CBWR", RECIPE["MKL_CBWR"])
    with pytest.raises(NumericsError, match="planned under numerics 'native'"):
        run_spec(dict(spec, numerics="native"))
    assert not Path(spec["out"]).exists()
    folder = run_spec(spec)
    doc = json.loads((folder / STAGE_FILE).read_text())["numerics"]
    assert doc["mode"] == "pinned" and doc["recipe"] == numerics.recipe_id()
    assert {k: doc["env"][k] for k in RECIPE} == RECIPE


def test_a_stage_process_started_without_the_recipe_applies_it(tmp_path):
    """``splatrl target`` from a shell that sets none of the recipe: the entry point applies it, and
    the stage folder's stage.json says so; started with numpy imported first, the stage refuses."""
    r = subprocess.run(["splatrl", "target", "--results", str(tmp_path)], env=_bare_env(), cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (folder,) = (tmp_path / "target").iterdir()
    doc = json.loads((folder / STAGE_FILE).read_text())["numerics"]
    assert doc["mode"] == "pinned" and {k: doc["env"][k] for k in RECIPE} == RECIPE
    assert doc["env"]["OPENBLAS_CORETYPE"] == os.environ.get("OPENBLAS_CORETYPE")  # the machine's, or Haswell
    late = subprocess.run([sys.executable, "-c", "import numpy, sys; from splatrl.cli import main; "
                           f"sys.exit(main(['target', '--results', {str(tmp_path / 'late')!r}]))"],
                          env=_bare_env(), cwd=ROOT, capture_output=True, text=True)
    assert late.returncode == 2 and "numpy imported before the recipe was applied" in late.stderr, late.stderr
    assert not (tmp_path / "late" / "target").exists() or not any((tmp_path / "late" / "target").iterdir())


@pytest.mark.slow
def test_the_pin_gives_gs_and_ppo_the_same_bytes_on_a_lesser_cpu():
    """A short GS and a short PPO training (``benchmarks/numerics.py probe``), each in a process
    with this CPU's own dispatch and in one "as if on an AVX2-only CPU": the same bytes under the
    recipe; without it (``SPLATRL_NUMERICS=native``) the pair differs, which shows that the test
    can see a difference (skipped on a CPU with nothing above AVX2 to turn off). About 30 s."""
    bench = _bench()
    args = ("--no-tsdf", "--no-dataset")
    own, lesser = bench.run_probe({}, *args), bench.run_probe(dict(bench.LESSER), *args)
    assert own["numerics"]["mode"] == lesser["numerics"]["mode"] == "pinned"
    assert (own["gs"], own["ppo"]) == (lesser["gs"], lesser["ppo"])
    native = {MODE_VAR: "native"}
    n_own, n_lesser = bench.run_probe(native, *args), bench.run_probe(dict(native, **bench.LESSER), *args)
    if n_own["numerics"]["torch_cpu_capability"] in ("AVX2", "DEFAULT") and not (
            set(n_own["numerics"]["numpy_dispatch"]) & set(RECIPE["NPY_DISABLE_CPU_FEATURES"].split())):
        pytest.skip(f"this CPU has no kernels above AVX2 to turn off (torch {n_own['numerics']['torch_cpu_capability']}, "
                    f"numpy {n_own['numerics']['numpy_dispatch']}): an unpinned pair cannot differ here")
    assert n_lesser["numerics"]["torch_cpu_capability"] == "AVX2"
    assert (n_own["gs"], n_own["ppo"]) != (n_lesser["gs"], n_lesser["ppo"]), "the unpinned pair did not differ"
    assert n_own["gs"] != own["gs"]  # the pin changed this CPU's own GS bytes: it was in force
