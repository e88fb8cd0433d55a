"""A procedural ACRIMSAT-like spacecraft in its body frame (= LVLH: x zenith, y along-track, z orbit normal).

The NASA ACRIMSAT model is not downloadable here, so the target is built from its published
dimensions: an octagonal bus about 0.79 m across and 0.69 m tall, and two deployed solar-array
wings giving a tip-to-tip span of about 1.78 m. An ACRIM-like instrument tube and an antenna dish
on a mast sit on the bus so that parts cast shadows on one another (the paper's failure mode is
about shadowing). By default the wings extend along ±z with panel normals along ±x (docs/conventions.md);
``wing_axis``/``panel_normal`` select other orientations.

Per-face part labels and materials (Lambertian albedo RGB and a specular weight) travel with the
mesh; panels are dark and glossy, the bus is gold multi-layer insulation.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from splatrl.config import Section
from splatrl.core.stagefiles import read_stage_json, stage_file_error

if TYPE_CHECKING:  # trimesh (with scipy and networkx, about 0.7 s) is imported where a mesh is built or read:
    import trimesh  # a stage job that never builds or reads the target (GS training, policies) skips it

AXES = {"x": 0, "y": 1, "z": 2}

# name -> (albedo RGB, specular weight). Panels darker and glossier than gold foil.
MATERIALS = {
    "bus": ((0.78, 0.58, 0.22), 0.15),
    "wing_pos": ((0.10, 0.13, 0.30), 0.55),
    "wing_neg": ((0.10, 0.13, 0.30), 0.55),
    "yoke": ((0.45, 0.45, 0.47), 0.10),
    "instrument": ((0.82, 0.82, 0.80), 0.20),
    "antenna": ((0.90, 0.90, 0.88), 0.05),
}
LABEL_NAMES = list(MATERIALS)


@dataclass(frozen=True)
class TargetConfig(Section):
    """Geometry of the procedural spacecraft (metres)."""

    section: ClassVar[str] = "target"

    bus_diameter_m: float
    """Octagonal bus across-flats diameter (ACRIMSAT: about 0.79 m)."""
    bus_height_m: float
    """Bus height along the panel-normal axis (ACRIMSAT: about 0.69 m)."""
    span_m: float
    """Deployed solar-array span, tip to tip: the characteristic span D (ACRIMSAT: about 1.78 m)."""
    wing_width_m: float
    """Width of each wing across the wing axis."""
    wing_gap_m: float
    """Gap between bus wall and wing root, bridged by a yoke."""
    panel_thickness_m: float
    wing_axis: str
    """Body axis along which the wings extend (docs/conventions.md: z, the orbit normal)."""
    panel_normal: str
    """Body axis of the panel normals (docs/conventions.md: x, zenith/nadir). Must differ from wing_axis."""
    shade_dish_radius_m: float
    """Self-shadowing variant: radius of a second antenna dish carried on a boom from the bus's
    zenith face to a point above the +wing's centre (0: none, the default target). The dish faces
    zenith, 0.3 m above the bus face, and shades the withheld wing while the Sun is within roughly
    45 degrees of zenith, a shadow that the coverage rule's sphere model cannot see."""


@dataclass
class Target:
    """The spacecraft mesh with per-face labels and materials (body frame, metres)."""

    mesh: trimesh.Trimesh
    face_labels: np.ndarray  # int [F]
    label_names: list[str]
    albedo: np.ndarray  # float [F,3]
    specular: np.ndarray  # float [F]
    radius: float  # bounding-sphere radius about the origin [m]
    span: float  # characteristic span D [m]
    wing_axis_vector: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    """Unit body-frame direction of the +wing (the wing the withheld cone is centred on)."""


def _frame(cfg: TargetConfig) -> np.ndarray:
    """Rotation taking the canonical build frame (wings along z, panel normal x) to the configured one."""
    w, p = AXES[cfg.wing_axis], AXES[cfg.panel_normal]
    third = 3 - w - p
    R = np.zeros((3, 3))
    R[w, 2] = 1.0
    R[p, 0] = 1.0
    # Third axis keeps the frame right-handed.
    R[third, 1] = 1.0
    if np.linalg.det(R) < 0:
        R[third, 1] = -1.0
    return R


def _part(mesh: trimesh.Trimesh, label: str):
    return mesh, LABEL_NAMES.index(label)


def build_target(cfg: TargetConfig) -> Target:
    """Build the spacecraft. Canonical frame: wings along z, panel normals along x, bus axis along x."""
    import trimesh

    r_bus = cfg.bus_diameter_m / 2.0
    h = cfg.bus_height_m
    parts = []
    # Octagonal bus: trimesh cylinders run along z; rotate onto x (the panel-normal axis).
    to_x = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])
    # An octagon's circumradius is larger than its across-flats radius.
    bus = trimesh.creation.cylinder(radius=r_bus / np.cos(np.pi / 8), height=h, sections=8)
    bus.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 8, [0, 0, 1]))
    bus.apply_transform(to_x)
    parts.append(_part(bus, "bus"))
    # Wings: thin plates in the y-z plane, normals ±x, from the yoke out to the tip.
    root = r_bus + cfg.wing_gap_m
    tip = cfg.span_m / 2.0
    for sign, label in ((1.0, "wing_pos"), (-1.0, "wing_neg")):
        length = tip - root
        wing = trimesh.creation.box(extents=[cfg.panel_thickness_m, cfg.wing_width_m, length])
        wing.apply_translation([0.12 * h, 0.0, sign * (root + length / 2.0)])
        parts.append(_part(wing, label))
        yoke = trimesh.creation.box(extents=[0.03, 0.05, cfg.wing_gap_m + 0.04])
        yoke.apply_translation([0.12 * h, 0.0, sign * (r_bus + cfg.wing_gap_m / 2.0 - 0.01)])
        parts.append(_part(yoke, "yoke"))
    # ACRIM-like instrument tube on the zenith face, offset along-track so it shadows the bus top.
    tube = trimesh.creation.cylinder(radius=0.11, height=0.34, sections=24)
    tube.apply_transform(to_x)
    tube.apply_translation([h / 2.0 + 0.17, 0.14, 0.05])
    parts.append(_part(tube, "instrument"))
    # Antenna: a mast on the nadir face carrying a shallow dish (cone) facing nadir.
    mast = trimesh.creation.cylinder(radius=0.02, height=0.18, sections=12)
    mast.apply_transform(to_x)
    mast.apply_translation([-h / 2.0 - 0.09, -0.12, 0.0])
    parts.append(_part(mast, "antenna"))
    dish = trimesh.creation.cone(radius=0.2, height=0.07, sections=32)
    dish.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [0, 1, 0]))
    dish.apply_translation([-h / 2.0 - 0.18, -0.12, 0.0])
    parts.append(_part(dish, "antenna"))
    if cfg.shade_dish_radius_m > 0:
        # Boom from the zenith face to above the +wing's centre, carrying a zenith-facing dish.
        z_mid = (root + tip) / 2.0
        top = np.array([h / 2.0 + 0.3, 0.0, z_mid])
        boom = trimesh.creation.cylinder(radius=0.015, segment=[[h / 2.0, 0.0, 0.2 * r_bus], top])
        parts.append(_part(boom, "antenna"))
        shade = trimesh.creation.cone(radius=cfg.shade_dish_radius_m, height=0.06, sections=32)
        shade.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
        shade.apply_translation(top)
        parts.append(_part(shade, "antenna"))

    labels = np.concatenate([np.full(len(m.faces), lab, dtype=np.int32) for m, lab in parts])
    mesh = trimesh.util.concatenate([m for m, _ in parts])
    R = _frame(cfg)
    T = np.eye(4)
    T[:3, :3] = R
    mesh.apply_transform(T)
    albedo = np.array([MATERIALS[LABEL_NAMES[i]][0] for i in labels], dtype=np.float32)
    specular = np.array([MATERIALS[LABEL_NAMES[i]][1] for i in labels], dtype=np.float32)
    radius = float(np.linalg.norm(mesh.vertices, axis=1).max())
    wing_vec = R @ np.array([0.0, 0.0, 1.0])
    ext = mesh.vertices @ wing_vec
    return Target(
        mesh=mesh,
        face_labels=labels,
        label_names=list(LABEL_NAMES),
        albedo=albedo,
        specular=specular,
        radius=radius,
        span=float(ext.max() - ext.min()),
        wing_axis_vector=wing_vec,
    )


TARGET_FILE = "target.json"
"""A target folder's record: part labels, radius, span D, wing axis (read by :func:`load_target`)."""
TARGET_MESH_FILE = "mesh.ply"
"""A target folder's triangle mesh (with per-face colours)."""
TARGET_GLB_FILE = "mesh.glb"  # the same mesh as glTF, for viewers
FACES_FILE = "faces.npz"
"""A target folder's per-face labels, albedo and specular weights."""


def save_target(target: Target, out: Path) -> None:
    """Write ``mesh.ply`` (with per-face colours), ``mesh.glb``, ``faces.npz`` and ``target.json``."""
    out = Path(out)
    mesh = target.mesh.copy()
    mesh.visual.face_colors = np.concatenate(
        [np.clip(target.albedo * 255, 0, 255).astype(np.uint8), np.full((len(mesh.faces), 1), 255, np.uint8)], axis=1
    )
    mesh.export(out / TARGET_MESH_FILE)
    mesh.export(out / TARGET_GLB_FILE)
    np.savez(out / FACES_FILE, face_labels=target.face_labels, albedo=target.albedo, specular=target.specular)
    meta = {
        "label_names": target.label_names,
        "radius": target.radius,
        "span": target.span,
        "characteristic_span_D": target.span,
        "wing_axis_vector": target.wing_axis_vector.tolist(),
        "n_vertices": int(len(mesh.vertices)),
        "n_faces": int(len(mesh.faces)),
        "faces_per_label": {n: int((target.face_labels == i).sum()) for i, n in enumerate(target.label_names)},
        "area_per_label_m2": {
            n: float(target.mesh.area_faces[target.face_labels == i].sum()) for i, n in enumerate(target.label_names)
        },
        "bounds_m": target.mesh.bounds.tolist(),
    }
    (out / TARGET_FILE).write_text(json.dumps(meta, indent=2))


def load_target(target_dir: Path) -> Target:
    """Load a target written by :func:`save_target` (stage folder ``results/target/<key>``)."""
    import zipfile

    import trimesh

    target_dir = Path(target_dir)
    meta = read_stage_json(target_dir / TARGET_FILE, "the target record (JSON with label_names, radius, span, "
                           "wing_axis_vector)", ("label_names", "radius", "span", "wing_axis_vector"))
    mesh_path, faces_path = target_dir / TARGET_MESH_FILE, target_dir / FACES_FILE
    try:
        mesh = trimesh.load(mesh_path, process=False, force="mesh")
    except Exception as e:  # trimesh raises many types for a damaged PLY
        raise stage_file_error(mesh_path, "the target's triangle mesh (PLY)", e) from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise stage_file_error(mesh_path, "the target's triangle mesh (PLY)", "no triangles")
    try:
        with np.load(faces_path, allow_pickle=False) as z:
            faces = {k: z[k] for k in ("face_labels", "albedo", "specular")}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise stage_file_error(faces_path, "per-face labels, albedo and specular (npz)", e) from e
    if len(faces["face_labels"]) != len(mesh.faces):
        raise stage_file_error(faces_path, f"one label per mesh face ({len(mesh.faces)})",
                               f"it has {len(faces['face_labels'])}")
    return Target(
        mesh=mesh,
        face_labels=faces["face_labels"],
        label_names=meta["label_names"],
        albedo=faces["albedo"],
        specular=faces["specular"],
        radius=float(meta["radius"]),
        span=float(meta["span"]),
        wing_axis_vector=np.asarray(meta["wing_axis_vector"], dtype=np.float64),
    )
