"""splatrl: reconstruction-driven reinforcement learning for satellite inspection.

Layers, lowest first (a package imports only lower layers; ``tests/test_architecture.py``):
``core`` (SH basis, image PSNR, JSON, guards, stage files) · ``config`` (YAML, schema, typed
sections) · ``orbit`` (HCW dynamics, Sun, eclipse), ``target`` (procedural spacecraft) ·
``render`` (ground-truth ray tracer, cameras, datasets) · ``gs`` (Gaussian splatting) · ``reward``
(PSNR grid, Sun-conditioned SH maps) · ``env`` (Gymnasium inspection sMDPs) · ``rl`` (sMDP PPO,
rollouts, capture sets), ``recon`` (TSDF meshes, surface metrics), ``stats`` (statistics over seeds) · ``plots`` · ``stages`` (one
module per pipeline stage) · ``pipeline`` (registry, content keys) · ``cli``.
Conventions (frames, cameras, Gaussians, SH order, target geometry, keys): ``docs/conventions.md``.
"""

__version__ = "0.1.0"

# The pinned numeric recipe (splatrl.core.numerics; docs/floats.md) goes into
# os.environ before any splatrl module imports numpy or torch: every `splatrl` process (the
# entry point, each stage job, benchmarks, tests) and the processes it starts compute under it.
from splatrl.core import numerics as _numerics  # noqa: E402  (imports only the standard library)

_numerics.apply()
