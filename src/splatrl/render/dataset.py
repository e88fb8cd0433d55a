"""Stage ``dataset``: ground-truth training and evaluation images with a withheld viewing cone.

Sun contexts: ``n_sun_contexts`` true anomalies evenly spaced around the orbit (the paper: 24,
about 15° apart, body-frame Sun in the orbital plane); contexts in eclipse are flagged and give no
training images. Training views are spread over the sphere outside the withheld cone, which is
centred on the +wing's body direction and covers ``withheld_fraction`` of the sphere (the paper:
5/6); the cone half-angle θ solves (1 - cos θ)/2 = fraction. The evaluation set is fixed by
``eval_seed`` alone (not the withheld fraction or the training seed), covers the full sphere and
every lit context, and is identical across datasets so models stay comparable.

Layout of a dataset folder::

    meta.json                   cone, Sun contexts, camera range, image size, counts
    transforms_train.json       nerfstudio-like frames (camera-to-world OpenGL matrix too)
    transforms_eval.json
    images/{train,eval}/NNNN.png       8-bit RGB
    depth/{train,eval}/NNNN.png        16-bit depth in units of depth_scale metres (0 = background)
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
from PIL import Image

from splatrl.config import Section
from splatrl.core.stagefiles import read_stage_json, stage_file_error
from splatrl.orbit import OrbitConfig, in_eclipse, sun_direction_body
from splatrl.render.camera import fibonacci_sphere, look_at
from splatrl.render.raytrace import GroundTruthRenderer

META_FILE = "meta.json"
"""A dataset folder's record (cone, Sun contexts, camera range, image size, counts): written by stage
``dataset``, read with :func:`read_meta`."""
DEPTH_SCALE = 1e-3  # metres per 16-bit depth unit; ranges up to 65 m
# OpenCV (x right, y down, z forward) -> OpenGL/nerfstudio (x right, y up, z back) camera axes.
CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class DatasetConfig(Section):
    """Dataset stage parameters (paper values in the comments of config/config.yaml)."""

    section: ClassVar[str] = "dataset"

    n_sun_contexts: int
    """Sun contexts evenly spaced in true anomaly (paper: 24)."""
    n_train: int
    """Training images over the lit contexts (paper: 720)."""
    withheld_fraction: float
    """Fraction of the view sphere withheld around the +wing (paper: 5/6). 0 withholds nothing."""
    width: int
    """Image width [px]; the paper states none (256: config/paper.yaml; config.yaml: 128 for 2 cores)."""
    height: int
    camera_distance_m: float
    """Camera range for dataset images; with zoom framing it only sets perspective strength."""
    n_eval_per_context: int
    """Evaluation views per lit context, over the full sphere (config/paper.yaml: 16)."""
    eval_seed: int
    """Seed of the evaluation set (fixed so every dataset shares it)."""


@dataclass
class Views:
    """A set of posed images (numpy arrays; N views of H x W pixels)."""

    images: np.ndarray  # float32 [N,H,W,3] in [0,1]
    masks: np.ndarray  # bool [N,H,W]
    depths: np.ndarray  # float32 [N,H,W] camera-z [m], 0 = background
    viewmats: np.ndarray  # float32 [N,4,4] world->camera (OpenCV)
    Ks: np.ndarray  # float32 [N,3,3]
    sun_dirs: np.ndarray  # float32 [N,3] body-frame unit Sun direction
    view_dirs: np.ndarray  # float32 [N,3] unit target->camera direction
    true_anomaly: np.ndarray  # float64 [N] rad
    eclipse: np.ndarray  # bool [N]
    in_cone: np.ndarray  # bool [N]
    context: np.ndarray  # int64 [N] Sun-context index (-1: not one of the dataset's contexts)
    width: int
    height: int

    def __len__(self) -> int:
        return int(self.images.shape[0])

    def subset(self, idx) -> "Views":
        """Views selected by an index array or boolean mask."""
        arrays = {f.name: getattr(self, f.name)[idx] for f in dataclasses.fields(self) if f.name not in ("width", "height")}
        return Views(**arrays, width=self.width, height=self.height)


def concat_views(*parts: Views) -> Views:
    """Concatenate view sets of the same image size (e.g. coarse training views + policy captures)."""
    if not parts:
        raise ValueError("concat_views needs at least one Views")
    sizes = {(p.width, p.height) for p in parts}
    if len(sizes) != 1:
        raise ValueError(f"concat_views: image sizes differ: {sorted(sizes)}")
    names = [f.name for f in dataclasses.fields(Views) if f.name not in ("width", "height")]
    arrays = {n: np.concatenate([getattr(p, n) for p in parts]) for n in names}
    return Views(**arrays, width=parts[0].width, height=parts[0].height)


def cone_half_angle(fraction: float) -> float:
    """Half-angle [rad] of a cone covering ``fraction`` of the sphere's solid angle."""
    return float(np.arccos(1.0 - 2.0 * fraction))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def sun_contexts(n: int, orbit: OrbitConfig) -> list[dict]:
    """The ``n`` Sun contexts: index, true anomaly [rad], body-frame Sun direction, eclipse flag."""
    nu = 2.0 * np.pi * np.arange(n) / n
    s = sun_direction_body(nu, orbit.sun_longitude, orbit.sun_elevation)
    ecl = in_eclipse(nu, orbit.altitude_m, orbit.sun_longitude, orbit.sun_elevation)
    return [
        {"index": int(i), "true_anomaly": float(nu[i]), "sun_dir": s[i].tolist(), "eclipse": bool(ecl[i])}
        for i in range(n)
    ]


def spread_directions(n: int, rng: np.random.Generator, axis: np.ndarray, half_angle: float, inside: bool = False):
    """``n`` well-spread unit directions outside (or inside) the cone (axis, half_angle) [rad].

    A randomly rotated Fibonacci lattice dense enough for the admissible region is filtered to the
    region and subsampled, which keeps views evenly spread but different for each Sun context.
    """
    frac_region = (1.0 - np.cos(half_angle)) / 2.0
    frac = frac_region if inside else 1.0 - frac_region
    if n == 0:
        return np.zeros((0, 3))
    m = int(np.ceil(n / max(frac, 1e-6) * 1.3)) + 8
    while True:
        d = fibonacci_sphere(m) @ random_rotation(rng).T
        ang = np.arccos(np.clip(d @ axis, -1.0, 1.0))
        keep = d[(ang < half_angle) if inside else (ang >= half_angle)]
        if len(keep) >= n:
            return keep[np.sort(rng.choice(len(keep), size=n, replace=False))]
        m *= 2


def transforms_file(split: str) -> str:
    """The camera record of a split, ``transforms_<split>.json`` (nerfstudio-like frames)."""
    return f"transforms_{split}.json"


def read_meta(dataset_dir: Path) -> dict:
    """The :data:`META_FILE` of a dataset folder; a missing or unreadable file raises
    :func:`~splatrl.core.stagefiles.stage_file_error` naming it and the dataset stage."""
    return read_stage_json(Path(dataset_dir) / META_FILE, "the dataset record (JSON with cone, Sun contexts, "
                           "camera range and image size)")


def write_split(out: Path, split: str, frames: list, renderer: GroundTruthRenderer, cfg: DatasetConfig,
                on_render=None) -> None:
    """Render ``frames`` and write them as images/<split>/, depth/<split>/ and transforms_<split>.json.

    ``on_render(i, frame, output)``, when given, sees each renderer output (e.g. to measure it).
    """
    (out / "images" / split).mkdir(parents=True)
    (out / "depth" / split).mkdir(parents=True)
    records = []
    for i, fr in enumerate(frames):
        o = renderer.render(fr["viewmat"], fr["K"], cfg.width, cfg.height, fr["sun_dir"], eclipse=fr["eclipse"])
        if on_render is not None:
            on_render(i, fr, o)
        name = f"{i:04d}.png"
        Image.fromarray(np.round(o["rgb"] * 255).astype(np.uint8)).save(out / "images" / split / name)
        depth_u16 = np.clip(np.round(o["depth"] / DEPTH_SCALE), 0, 65535).astype(np.uint16)
        Image.fromarray(depth_u16).save(out / "depth" / split / name)
        c2w_gl = np.linalg.inv(fr["viewmat"]) @ CV_TO_GL
        records.append(
            {
                "file_path": f"images/{split}/{name}",
                "depth_file_path": f"depth/{split}/{name}",
                "transform_matrix": c2w_gl.tolist(),
                "viewmat": np.asarray(fr["viewmat"]).tolist(),
                "K": np.asarray(fr["K"]).tolist(),
                "view_dir": np.asarray(fr["view_dir"]).tolist(),
                "sun_dir": list(fr["sun_dir"]),
                "true_anomaly": fr["true_anomaly"],
                "eclipse": fr["eclipse"],
                "context": fr["context"],
                "in_cone": bool(fr["in_cone"]),
            }
        )
    K0 = frames[0]["K"] if frames else np.eye(3)
    doc = {
        "camera_model": "OPENCV",
        "w": cfg.width,
        "h": cfg.height,
        "fl_x": float(K0[0][0]),
        "fl_y": float(K0[1][1]),
        "cx": float(K0[0][2]),
        "cy": float(K0[1][2]),
        "depth_scale": DEPTH_SCALE,
        "frames": records,
    }
    (out / transforms_file(split)).write_text(json.dumps(doc))


def build_frames(cfg: DatasetConfig, orbit: OrbitConfig, radius: float, axis: np.ndarray, seed: int):
    """Camera and Sun metadata of the training and evaluation frames (no rendering)."""
    contexts = sun_contexts(cfg.n_sun_contexts, orbit)
    lit = [c for c in contexts if not c["eclipse"]]
    if not lit:
        raise ValueError(f"all {cfg.n_sun_contexts} Sun contexts are in eclipse: no training images possible")
    theta = cone_half_angle(cfg.withheld_fraction)

    def frame(view_dir, ctx):
        vm, K = look_at(view_dir, cfg.camera_distance_m, radius, cfg.width, cfg.height)
        ang = np.arccos(np.clip(np.dot(view_dir, axis), -1.0, 1.0))
        return {
            "viewmat": vm,
            "K": K,
            "view_dir": np.asarray(view_dir, dtype=np.float64),
            "sun_dir": ctx["sun_dir"],
            "true_anomaly": ctx["true_anomaly"],
            "eclipse": ctx["eclipse"],
            "context": ctx["index"],
            "in_cone": bool(cfg.withheld_fraction > 0 and ang < theta),
        }

    rng = np.random.default_rng(seed)
    per = np.full(len(lit), cfg.n_train // len(lit))
    per[: cfg.n_train % len(lit)] += 1
    train = [
        frame(d, ctx)
        for ctx, k in zip(lit, per)
        for d in spread_directions(int(k), rng, axis, theta if cfg.withheld_fraction > 0 else 0.0)
    ]
    erng = np.random.default_rng(cfg.eval_seed)
    evals = [frame(d, ctx) for ctx in lit for d in spread_directions(cfg.n_eval_per_context, erng, axis, 0.0)]
    return contexts, train, evals


def _read_png(path: Path, shape: tuple[int, ...], what: str) -> np.ndarray:
    """A dataset PNG as float32 of ``shape``; a missing, truncated or mis-shaped file raises
    :func:`~splatrl.core.stagefiles.stage_file_error` naming it and the dataset stage."""
    expected = f"{what} PNG of shape {shape}"
    try:
        with Image.open(path) as im:
            a = np.asarray(im, dtype=np.float32)
    except (OSError, ValueError, SyntaxError) as e:  # PIL: truncated/corrupt files raise OSError/SyntaxError
        raise stage_file_error(path, expected, e) from e
    if a.shape != shape:
        raise stage_file_error(path, expected, f"its shape is {a.shape}")
    return a


def view_geometry(dataset_dir: Path, split: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """View directions [N,3], body-frame Sun directions [N,3] and eclipse flags [N] of a split,
    read from its ``transforms_<split>.json`` alone (no image is decoded): what the coverage rule
    needs of the coarse training views."""
    path = Path(dataset_dir) / transforms_file(split)
    doc = read_stage_json(path, f"the {split} split's camera record (JSON with frames)", ("frames",))
    frames = doc["frames"]
    return (np.array([f["view_dir"] for f in frames], dtype=np.float64).reshape(-1, 3),
            np.array([f["sun_dir"] for f in frames], dtype=np.float64).reshape(-1, 3),
            np.array([f["eclipse"] for f in frames], dtype=bool))


def load_views(dataset_dir: Path, split: str) -> Views:
    """Load split ``"train"`` or ``"eval"`` of a finished dataset folder as :class:`Views`."""
    dataset_dir = Path(dataset_dir)
    if split not in ("train", "eval"):
        raise ValueError(f"split must be 'train' or 'eval', got {split!r}")
    path = dataset_dir / transforms_file(split)
    expected = f"the {split} split's camera record (JSON with w, h, depth_scale, frames)"
    doc = read_stage_json(path, expected, ("frames", "w", "h", "depth_scale"))
    frames = doc["frames"]
    h, w = int(doc["h"]), int(doc["w"])
    n = len(frames)
    if n == 0:
        raise stage_file_error(path, expected, "it has no frames")
    images = np.zeros((n, h, w, 3), dtype=np.float32)
    depths = np.zeros((n, h, w), dtype=np.float32)
    for i, fr in enumerate(frames):
        images[i] = _read_png(dataset_dir / fr["file_path"], (h, w, 3), "an RGB image") / 255.0
        depths[i] = _read_png(dataset_dir / fr["depth_file_path"], (h, w), "a 16-bit depth map") * doc["depth_scale"]

    def arr(key, dtype, shape=()):
        try:
            a = np.asarray([fr[key] for fr in frames], dtype=dtype)
        except (KeyError, TypeError, ValueError) as e:
            raise stage_file_error(path, f"{expected}: every frame with {key!r}", e) from e
        if a.shape[1:] != shape:
            raise stage_file_error(path, f"{expected}: {key!r} of shape {shape} per frame", f"got {a.shape[1:]}")
        return a

    return Views(
        images=images,
        masks=depths > 0,
        depths=depths,
        viewmats=arr("viewmat", np.float32, (4, 4)),
        Ks=arr("K", np.float32, (3, 3)),
        sun_dirs=arr("sun_dir", np.float32, (3,)),
        view_dirs=arr("view_dir", np.float32, (3,)),
        true_anomaly=arr("true_anomaly", np.float64),
        eclipse=arr("eclipse", bool),
        in_cone=arr("in_cone", bool),
        context=arr("context", np.int64),
        width=w,
        height=h,
    )
