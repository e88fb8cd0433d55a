"""The pinned numeric recipe (:mod:`splatrl.core.numerics`): which of its settings fixes which
output, and what the pin costs.

``probe`` (one process): a short GS training on synthetic teacher views (120 iterations, 32 px,
densification on), a short sMDP PPO training (coverage env, 768 decisions; with the default
``ppo.implementation`` and with SB3's arithmetic), a TSDF fusion of the
teacher's depth maps, the tiny config's ``target`` and ``dataset`` stages (ray-traced views) and
numpy's own transcendental loops; prints JSON with a SHA-256 of each (final GS parameters, policy
weights, mesh, the dataset folder's manifest, the arrays) and the process's numeric record.

``table``: ``probe`` in a fresh process per environment: native, the recipe, and the recipe
without one of its variables, and the recipe with OpenBLAS's AVX-512 kernels
(``OPENBLAS_CORETYPE=SkylakeX``, against Haswell), each once with this CPU's own dispatch and once
"as if on an AVX2-only CPU" (:data:`LESSER`: torch's capability avx2, numpy's AVX-512 targets off,
MKL and oneDNN capped at AVX2); an output whose hash differs between the two of a pair depends on
the CPU under that environment.

``cost``: GS iterations/s (``benchmarks/gs_train.py``) and PPO decisions/s (``benchmarks/ppo.py``)
under ``SPLATRL_NUMERICS=native`` and pinned, alternating, best of ``--repeats``, and their ratio.

    .venv/bin/python benchmarks/numerics.py table
    .venv/bin/python benchmarks/numerics.py cost [--repeats 2]
    .venv/bin/python benchmarks/numerics.py probe [--no-ppo] [--no-tsdf]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Only the standard-library module: the driver itself must not load numpy (and importing it
# through splatrl applies the recipe, which :func:`base_env` undoes for the children).
sys.path.insert(0, str(ROOT / "src"))
from splatrl.core import numerics  # noqa: E402

LESSER = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
}
"""Environment of a process "as if on an AVX2-only CPU": each library's own cap on its dispatch."""
OUTPUTS = ("gs", "ppo", "ppo_sb3", "tsdf", "dataset", "npmath")


def base_env() -> dict:
    """This process's environment as it was before ``import splatrl`` applied the recipe, without
    the variables this script sets (the machine's OpenBLAS settings stay)."""
    env = numerics.original_environ()
    for var in {*numerics.RECIPE, *LESSER, numerics.MODE_VAR}:
        env.pop(var, None)
    return env


def _sha(chunks) -> str:
    h = hashlib.sha256()
    for c in chunks:
        h.update(c)
    return h.hexdigest()[:16]


def probe(ppo: bool = True, tsdf: bool = True, dataset: bool = True) -> dict:
    import splatrl  # noqa: F401  (the recipe, before numpy)

    import numpy as np
    import torch

    sys.path.insert(0, str(ROOT / "tests"))
    from synthetic_gs import teacher_views  # the test fixture

    from splatrl.config import default_config
    from splatrl.gs.train import train

    torch.set_num_threads(1)
    out = {"numerics": numerics.record()}
    views = teacher_views(n_views=12, size=32, n_gaussians=80, seed=0)
    cfg = dict(default_config()["gs"], iterations=120, init_points=300, densify_from=20, densify_until=100,
               densify_interval=20, opacity_reset_interval=1000, sh_degree_interval=40, log_interval=20, backend="cpu")
    model, _ = train(views, cfg, seed=3, progress=False)
    out["gs"] = _sha(v.detach().contiguous().numpy().tobytes() for _, v in sorted(model.state_dict().items()))
    if ppo:
        from splatrl.config import deep_update
        from splatrl.rl.config import PPOConfig
        from splatrl.rl.train import make_env_factory, train_policy

        short = deep_update(default_config(), {"env": {"max_orbits": 0.3}})
        pcfg = PPOConfig.default(total_timesteps=768, n_envs=2, n_steps=128, batch_size=64, n_epochs=2)
        for name, impl in (("ppo", pcfg.implementation), ("ppo_sb3", "sb3")):  # the default arithmetic, and SB3's
            cfg_i = dataclasses.replace(pcfg, implementation=impl)
            policy, _, _ = train_policy(make_env_factory(short, "coverage"), cfg_i, seed=3, progress_bar=False)
            out[name] = _sha(v.detach().contiguous().numpy().tobytes() for _, v in sorted(policy.policy.state_dict().items()))
    if tsdf:
        from splatrl.recon.tsdf import fuse_tsdf

        mesh = fuse_tsdf(views.depths, views.viewmats, views.Ks, voxel_size=0.05, truncation=0.15, depth_max=10.0)
        out["tsdf"] = _sha([np.asarray(mesh.vertices).tobytes(), np.asarray(mesh.faces).tobytes()])
    if dataset:
        import tempfile

        from splatrl.core.stagefiles import manifest
        from splatrl.pipeline import load_config, ordered, plan
        from splatrl.pipeline.runner import run_spec

        cfg = load_config([ROOT / "config" / "config.yaml", ROOT / "config" / "tiny.yaml"])
        with tempfile.TemporaryDirectory() as tmp:
            for job in ordered(plan(cfg)["dataset"]):
                folder = run_spec(job.spec(Path(tmp)))
            out["dataset"] = _sha(f"{k}:{v['sha256']}".encode() for k, v in sorted(manifest(folder).items()))
    # numpy's own dispatched loops: transcendental and reducing functions in float32 and float64
    x = np.random.default_rng(0).uniform(-3, 3, 100_003)
    ops = (np.exp, np.log1p, np.sin, np.cos, np.tanh, np.arctan, np.sqrt, np.cbrt)
    out["npmath"] = _sha(op(np.abs(x).astype(t) if op in (np.log1p, np.sqrt) else x.astype(t)).tobytes()
                         for t in (np.float32, np.float64) for op in ops)
    return out


def run_probe(extra: dict, *args: str) -> dict:
    """:func:`probe` in a fresh process (niced) under :func:`base_env` + ``extra``."""
    env = dict(base_env(), **extra)
    r = subprocess.run(["nice", sys.executable, __file__, "probe", *args], env=env, capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"probe under {extra} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def environments() -> dict[str, dict]:
    """The probed environments by name (see the module docstring)."""
    native = {numerics.MODE_VAR: numerics.NATIVE}
    envs = {"native": native, "pinned": {}}
    for var in numerics.RECIPE:  # the recipe without var: native mode, the other variables by hand
        envs[f"pinned - {var}"] = dict(native, **{k: v for k, v in numerics.RECIPE.items() if k != var})
    # OpenBLAS's AVX-512 kernels (what it may pick where OPENBLAS_CORETYPE is unset), against the
    # recipe's Haswell ones on the lesser side
    envs["pinned, OPENBLAS_CORETYPE=SkylakeX"] = {"OPENBLAS_CORETYPE": "SkylakeX"}
    return envs


def table(args) -> int:
    rows = []
    print("own dispatch hash, then '=' when the lesser-CPU process gives the same bytes, else '≠' and its hash")
    print(f"{'environment':34s} " + " ".join(f"{o:>17s}" for o in OUTPUTS))
    for name, env in environments().items():
        own = run_probe(env)
        lesser = run_probe({**LESSER, **env, **({"OPENBLAS_CORETYPE": "Haswell"} if "OPENBLAS_CORETYPE" in env else {})})
        rows.append({"environment": name, "own": own, "lesser": lesser})
        cells = []
        for o in OUTPUTS:
            same = own.get(o) == lesser.get(o)
            cells.append(f"{own.get(o, '')[:8]}=" if same else f"{own.get(o, '')[:8]}≠{lesser.get(o, '')[:8]}")
        print(f"{name:34s} " + " ".join(f"{c:>17s}" for c in cells), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


def _bench(script: str, argv: list[str], pattern: str, mode: str) -> float:
    env = dict(base_env(), **{numerics.MODE_VAR: mode})
    r = subprocess.run(["nice", sys.executable, str(ROOT / "benchmarks" / script), *argv], env=env,
                       capture_output=True, text=True, cwd=ROOT)
    if r.returncode:
        raise RuntimeError(f"{script} ({mode}) failed:\n{r.stderr[-3000:]}")
    m = re.search(pattern, r.stdout)
    if not m:
        raise RuntimeError(f"{script} ({mode}): no {pattern!r} in its output:\n{r.stdout[-2000:]}")
    return float(m.group(1))


def cost(args) -> int:
    gs_argv = ["--gaussians", str(args.gaussians), "--steps", str(args.steps), "--repeats", "1", "--threads", "1",
               "--no-breakdown"]
    ppo_argv = ["--decisions", str(args.decisions), "--repeats", "1"]
    best: dict = {}
    for _ in range(args.repeats):
        for mode in (numerics.NATIVE, numerics.PINNED):
            ms = _bench("gs_train.py", gs_argv, r"([\d.]+) ms per iteration", mode)
            best.setdefault(("gs", mode), []).append(1000.0 / ms)
            dps = _bench("ppo.py", ppo_argv, args.ppo_pattern, mode)
            best.setdefault(("ppo", mode), []).append(dps)
    for what, unit in (("gs", "GS iterations/s"), ("ppo", "PPO decisions/s (numpy path, CPU)")):
        nat, pin = max(best[(what, numerics.NATIVE)]), max(best[(what, numerics.PINNED)])
        print(f"{unit:32s} native {nat:9.1f}   pinned {pin:9.1f}   pinned/native {pin / nat:.3f}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("probe")
    p.add_argument("--no-ppo", action="store_true")
    p.add_argument("--no-tsdf", action="store_true")
    p.add_argument("--no-dataset", action="store_true")
    t = sub.add_parser("table")
    t.add_argument("--json", help="also write the hashes here")
    c = sub.add_parser("cost")
    c.add_argument("--repeats", type=int, default=2)
    c.add_argument("--gaussians", type=int, default=5000)
    c.add_argument("--steps", type=int, default=100)
    c.add_argument("--decisions", type=int, default=8192)
    c.add_argument("--ppo-pattern", default=r"(?m)^numpy\s+[\d.]+ decisions/s wall\s+([\d.]+) decisions/s CPU",
                   help="regex with one group: the decisions/s figure in benchmarks/ppo.py's output")
    args = ap.parse_args()
    if args.cmd == "probe":
        print(json.dumps(probe(not args.no_ppo, not args.no_tsdf, not args.no_dataset)))
        return 0
    return table(args) if args.cmd == "table" else cost(args)


if __name__ == "__main__":
    sys.exit(main())
