"""Procedural ACRIMSAT-like spacecraft: the inspection target.

``build_target(cfg)`` makes the mesh with per-face part labels and materials;
``save_target`` / ``load_target`` move it through a stage folder.
"""

from splatrl.target.spacecraft import Target, TargetConfig, build_target, load_target, save_target

__all__ = ["Target", "TargetConfig", "build_target", "load_target", "save_target"]
