"""Typed configs of the geometric-evaluation stages, built from the YAML sections ``mesh`` and ``metrics``.

The paper gives no TSDF or sampling parameters; config/config.yaml holds this project's choices,
each with its reason there and in the field's docstring. Lengths are relative to the target's
characteristic span D (``target.json``), so one config fits any target size. Types and ranges are
the config schema's (``schemas/config.schema.yaml``) and ``mesh.truncation >= mesh.voxel_size`` is a
value rule (:data:`splatrl.config.VALUE_RULES`): both are checked before a job runs and when a
section is built; ``metrics.withheld_part`` names a part of the target (a rule of
:data:`splatrl.validation.CROSS_RULES`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from splatrl.config import Section


@dataclass(frozen=True)
class MeshConfig(Section):
    """Config of stage ``mesh``: depth rendering at fixed full-sphere views and TSDF fusion."""

    section: ClassVar[str] = "mesh"

    n_views: int
    """Full-sphere view directions (Fibonacci lattice), the same for every model, >= 1."""
    width: int | None
    """Depth-map width [px], >= 8; None uses the dataset's ``meta.json`` width."""
    height: int | None
    """Depth-map height [px], >= 8; None uses the dataset's ``meta.json`` height."""
    depth: str
    """Depth fused from a GS model: ``"median"`` (the depth bin where the accumulated opacity
    crosses α/2, then the weighted mean depth of that bin; see ``median_bins``) or ``"expected"``
    (Σ w_i z_i / α, the rasterizer's depth). Measured on the default coarse model: median gives the
    same Chamfer (0.0123 vs 0.0121 D) but a lower Hausdorff distance (0.112 vs 0.164 D) and a higher
    F-score (0.600 vs 0.561), and fewer mesh points more than 5 cm inside the bus (5.8 % vs 9.8 %
    of the samples): the expected depth of pixels mixing a semi-transparent front with a surface
    behind lands in between. The ground-truth floor fuses the ray tracer's depth."""
    median_bins: int
    """Depth bins over [range - r, range + r] (r: the target's bounding radius) for the median
    depth, >= 2 (B bins cost 2B - 2 composited channels; the rasterizer blends 15 per pass, so 16
    bins take 2 passes, 8 bins 1). 16 bins are 13 cm deep at the default target: front and back of
    the bus (0.79 m) never share one. On the default coarse model (96 views, 128 px, 2 cores):
    16 bins 8.4 s, F-score 0.600; 8 bins 4.2 s, 0.595; 32 bins 20 s, 0.600."""
    alpha_threshold: float
    """Pixels of a GS depth map whose accumulated opacity α is below this are left out, in (0, 1)."""
    voxel_size: float
    """TSDF voxel edge relative to D (0.005 D = 8.9 mm for the 1.78 m target, about half the
    128-px footprint of 17 mm at the target), in (0, 0.1]."""
    truncation: float
    """TSDF truncation distance relative to D (3 voxels), in (0, 0.5]; must be >= voxel_size."""
    min_views: int
    """Voxels integrated from fewer views than this are left out of the surface, >= 1 (2 drops
    Gaussian floaters that a single view sees)."""



@dataclass(frozen=True)
class MetricsConfig(Section):
    """Config of stage ``metrics``: surface sampling and the distance thresholds."""

    section: ClassVar[str] = "metrics"

    n_points: int
    """Points sampled uniformly by area on the predicted and on the ground-truth surface (the same
    count on both, seeded by the top-level ``seed``), >= 100."""
    fscore_threshold: float
    """Distance threshold of the F-score and the withheld-wing completeness, relative to D
    (0.01 D = 17.8 mm, one 128-px pixel footprint at the target), in (0, 1]."""
    withheld_part: str
    """Part label (``target.json`` label_names) of the withheld wing: the +wing, on which the
    withheld cone is centred."""
