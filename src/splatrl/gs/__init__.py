"""Gaussian splatting: the compiled C library and its threads (``native``), rasterizer backends
and their device resolution (``raster``: compiled C, the PyTorch reference, gsplat on CUDA), the
Sun-conditioned Gaussian model (``model``), its 3DGS trainer (``train``, configured by
``config.GSConfig``) and its forward-only renders for evaluation (``infer``). The stages that train models are ``splatrl.stages.coarse_gs`` and
``splatrl.stages.refine``."""
