"""splatrl: reconstruction-driven reinforcement learning for satellite inspection.

Subpackages follow the paper's concepts: ``orbit`` (HCW dynamics, Sun, eclipse), ``target``
(procedural spacecraft), ``render`` (ground-truth ray tracer and cameras), ``gs`` (Gaussian
splatting), ``reward`` (PSNR grid and Sun-conditioned SH model), ``env`` (Gymnasium inspection
environments), ``rl`` (sMDP PPO), ``recon`` (TSDF meshing and metrics), ``plots``, ``stats``.
"""

__version__ = "0.1.0"
