"""Gaussian splatting: rasterizer backends (``raster``), the Sun-conditioned Gaussian model
(``model``), its trainer (``train``, configured by ``config.GSConfig``) and the coarse_gs stage
(``stage``)."""
