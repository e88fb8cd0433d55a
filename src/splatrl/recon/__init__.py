"""Geometric evaluation: TSDF meshes of Gaussian models and of the ground-truth depth, surface
metrics (Chamfer, Hausdorff-95, Hausdorff, F-score, withheld-wing restrictions) and Table 1."""

from splatrl.recon.config import MeshConfig, MetricsConfig
from splatrl.recon.metrics import evaluate_surface, fscore, sample_surface, surface_distances
from splatrl.recon.tsdf import fuse_tsdf, gs_depth_maps, gt_depth_maps, mesh_views

__all__ = ["MeshConfig", "MetricsConfig", "surface_distances", "fscore", "sample_surface", "evaluate_surface",
           "fuse_tsdf", "gs_depth_maps", "gt_depth_maps", "mesh_views"]
