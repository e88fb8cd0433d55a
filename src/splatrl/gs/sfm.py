"""The chaser's own points: structure from motion on its captured images at their known poses.

A refined model starts from the coarse set's points (the prior model's stand-in) plus what the
captures themselves give. ``refine.capture_points`` says what that is:

* ``sfm`` (default): points that COLMAP (through pycolmap, the 3DGS community's tool) triangulates
  from the captured images: SIFT features of each capture and of its nearest coarse views, matched
  and geometrically verified only on pairs that can overlap (view directions within
  ``max_pair_angle_deg``: captures among themselves, and each capture with its
  ``coarse_neighbours`` nearest coarse views), then COLMAP's point triangulator at the known poses
  (a chaser knows its relative pose from navigation; no pose is estimated). A dark capture yields
  no features, so it hands over no geometry. Points outside the sphere the cameras frame
  (:func:`framing_radius`) are dropped: they cannot be the target the images show.
* ``depth``: every foreground pixel of each capture's ground-truth depth map (**an oracle**: a
  depth sensor the chaser does not carry; shadowed pixels included), the earlier default.
* ``none``: no points from the captures: they supervise by their images alone.

The defaults that differ from COLMAP's, each because of this camera (128 px images of a 2 m target
at 20 m, focal length ~1300 px): ``min_inliers`` 8 (COLMAP: 15; a textureless target gives 10-20
keypoints per image), and a focal-length ratio bound of 100 (COLMAP's 10 marks a focal length above
10 × the image size as bogus and skips the camera: here it is 10.2 ×). Every random draw is seeded
and every step single-threaded, so a rerun gives the same points.

:func:`capture_points` runs it on the coarse views and the capture sets; :func:`write_points`
writes the cloud (PLY) and its report.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CAPTURE_POINT_MODES = ("sfm", "depth", "none")
"""``refine.capture_points``: what the captures add to a refined model's initial points."""
SFM_POINTS_FILE = "sfm_points.ply"
"""The triangulated cloud in a refine folder (x, y, z [m], RGB, track length, reprojection error)."""
SFM_REPORT_FILE = "sfm.json"
"""Its report: counts, track lengths, reprojection errors, keypoints per image, pairs (no times)."""


@dataclass(frozen=True)
class SfMConfig:
    """``refine.sfm``: the pair selection and the two bounds that differ from COLMAP's defaults."""

    max_pair_angle_deg: float = 30.0
    """Pairs matched: view directions at most this far apart (beyond it, little overlap)."""
    coarse_neighbours: int = 4
    """Coarse views matched with each capture: its nearest this many (within the angle bound)."""
    min_inliers: int = 8
    """Geometrically verified matches a pair needs (COLMAP's ``min_num_inliers``, default 15)."""
    max_reproj_error_px: float = 4.0
    """Largest reprojection error of an observation kept in a track (COLMAP's default)."""
    min_track_length: int = 2
    """Observations a point needs to be kept (2: two-view tracks kept)."""

    @classmethod
    def from_dict(cls, d: dict) -> "SfMConfig":
        unknown = sorted(set(d) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"refine.sfm: unknown key(s) {unknown}; known: {sorted(cls.__dataclass_fields__)}")
        out = cls(**d)
        if not 0.0 < out.max_pair_angle_deg <= 180.0:
            raise ValueError(f"refine.sfm.max_pair_angle_deg must be in (0, 180], got {out.max_pair_angle_deg}")
        if out.coarse_neighbours < 0 or out.min_inliers < 1 or out.min_track_length < 2:
            raise ValueError(f"refine.sfm: coarse_neighbours >= 0, min_inliers >= 1 and min_track_length >= 2, got {d}")
        return out


@dataclass
class SfMPoints:
    """A triangulated cloud and what it took."""

    points: np.ndarray  # float32 [M,3] world [m]
    colors: np.ndarray  # float32 [M,3] in [0,1]
    dirs: np.ndarray  # float32 [M,3] unit: from the point towards the mean of the cameras that saw it
    track_lengths: np.ndarray  # int [M]
    errors: np.ndarray  # float [M] mean reprojection error [px]
    report: dict


@dataclass(frozen=True)
class ImageSet:
    """Posed image files of one folder: ``names`` (paths relative to ``folder``), world→camera
    ``viewmats`` [N,4,4], intrinsics ``Ks`` [N,3,3] and unit view directions [N,3]."""

    folder: Path
    names: tuple[str, ...]
    viewmats: np.ndarray
    Ks: np.ndarray
    view_dirs: np.ndarray

    @classmethod
    def of_split(cls, folder: Path, views) -> "ImageSet":
        """The ``train`` split of a dataset or capture folder (its ``transforms_train.json`` names
        the files in the order of ``views``, :func:`splatrl.render.dataset.load_views`)."""
        from splatrl.core.stagefiles import read_stage_json
        from splatrl.render.dataset import transforms_file

        doc = read_stage_json(Path(folder) / transforms_file("train"), "the train split's camera record", ("frames",))
        names = tuple(fr["file_path"] for fr in doc["frames"])
        if len(names) != len(views):
            raise ValueError(f"{folder}: {len(names)} frames against {len(views)} views")
        return cls(Path(folder), names, np.asarray(views.viewmats, np.float64), np.asarray(views.Ks, np.float64),
                   np.asarray(views.view_dirs, np.float64))  # fmt: skip


def framing_radius(sets: list[ImageSet]) -> float:
    """Radius [m] of the sphere about the body origin that the cameras of ``sets`` frame: the
    median over their views of range × (half the image's smaller side) / focal length, as
    :func:`splatrl.gs.train.scene_bound` (the dataset's framing: 1.05 × the target's radius)."""
    vals = []
    for s in sets:
        for vm, K in zip(s.viewmats, s.Ks):
            centre = -vm[:3, :3].T @ vm[:3, 3]
            vals.append(float(np.linalg.norm(centre)) * min(K[0, 2], K[1, 2]) / K[0, 0])
    if not vals:
        raise ValueError("sfm: no camera to bound the scene by")
    return float(np.median(vals))


def select_pairs(captures: np.ndarray, coarse: np.ndarray, max_angle_deg: float, neighbours: int) -> tuple:
    """Index pairs to match: (capture i, capture j) for i < j within ``max_angle_deg``, and (capture
    i, coarse k) for each capture's ``neighbours`` nearest coarse views within it. ``captures``
    [C,3], ``coarse`` [K,3] unit view directions. Returns (capture pairs [[i, j]], capture-coarse
    pairs [[i, k]]) in index order."""
    cos_b = np.cos(np.radians(max_angle_deg))
    cc = captures @ captures.T
    cap = [(i, j) for i in range(len(captures)) for j in range(i + 1, len(captures)) if cc[i, j] >= cos_b]
    near = []
    if neighbours > 0 and len(coarse):
        ck = captures @ coarse.T
        for i in range(len(captures)):
            order = np.argsort(-ck[i], kind="stable")[:neighbours]
            near += [(i, int(k)) for k in sorted(order) if ck[i, k] >= cos_b]
    return cap, near


@contextlib.contextmanager
def _quiet_glog():
    """COLMAP logs every image through glog; keep its warnings and errors only."""
    import pycolmap

    old = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 1
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = old


def capture_points(coarse: ImageSet, captures: list[ImageSet], cfg: SfMConfig, work: Path | None = None) -> SfMPoints:
    """The points COLMAP triangulates from ``captures`` (one or more capture sets, matched together)
    and their nearest ``coarse`` views, at the known poses. ``work``: a scratch folder (default: a
    temporary one, removed). All images must share one pinhole camera (the dataset's)."""
    import pycolmap

    t_start = time.perf_counter()
    cap_imgs = [(s, i) for s in captures for i in range(len(s.names))]
    cap_dirs = np.asarray([s.view_dirs[i] for s, i in cap_imgs]).reshape(-1, 3)
    pairs_cc, pairs_ck = select_pairs(cap_dirs, coarse.view_dirs, cfg.max_pair_angle_deg, cfg.coarse_neighbours)
    # images by a unique name: capture sets and the coarse set each in their own sub-folder of links
    K = captures[0].Ks[0] if captures and len(captures[0].names) else coarse.Ks[0]
    entries: dict[str, tuple[Path, np.ndarray, np.ndarray]] = {}  # name -> (file, viewmat, K)
    cap_names = []
    for si, s in enumerate(captures):
        for i, n in enumerate(s.names):
            cap_names.append(f"c{si}/{n}")
            entries[cap_names[-1]] = (s.folder / n, s.viewmats[i], s.Ks[i])
    coarse_used = sorted({k for _, k in pairs_ck})
    for k in coarse_used:
        entries[f"coarse/{coarse.names[k]}"] = (coarse.folder / coarse.names[k], coarse.viewmats[k], coarse.Ks[k])
    for name, (_, _, Ki) in entries.items():
        if not np.allclose(Ki, K, rtol=1e-6, atol=1e-6):
            raise ValueError(f"sfm: image {name} has another camera (K {Ki.tolist()} against {K.tolist()})")
    pair_names = [(cap_names[i], cap_names[j]) for i, j in pairs_cc]
    pair_names += [(cap_names[i], f"coarse/{coarse.names[k]}") for i, k in pairs_ck]
    report = {"n_capture_images": len(cap_names), "n_coarse_images": len(coarse_used), "n_pairs": len(pair_names),
              "n_capture_pairs": len(pairs_cc), "n_coarse_pairs": len(pairs_ck), "config": vars(cfg)}  # fmt: skip
    tmp = Path(tempfile.mkdtemp(prefix="splatrl_sfm_")) if work is None else Path(work)
    try:
        images = tmp / "images"
        for name, (src, _, _) in entries.items():
            dst = images / name
            dst.parent.mkdir(parents=True, exist_ok=True)
            if not dst.exists():
                os.symlink(Path(src).resolve(), dst)
        (tmp / "pairs.txt").write_text("".join(f"{a} {b}\n" for a, b in pair_names))
        db = tmp / "database.db"
        if db.exists():
            db.unlink()
        with _quiet_glog():
            reader = pycolmap.ImageReaderOptions()
            reader.camera_model = "PINHOLE"
            reader.camera_params = ",".join(str(float(x)) for x in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
            extraction = pycolmap.FeatureExtractionOptions()
            extraction.num_threads = 1
            t0 = time.perf_counter()
            pycolmap.extract_features(db, images, image_names=sorted(entries), camera_mode=pycolmap.CameraMode.SINGLE,
                                      reader_options=reader, extraction_options=extraction,
                                      device=pycolmap.Device.cpu)  # fmt: skip
            extract_s = time.perf_counter() - t0
            matching = pycolmap.FeatureMatchingOptions()
            matching.num_threads = 1
            pairing = pycolmap.ImportedPairingOptions()
            pairing.match_list_path = tmp / "pairs.txt"
            verify = pycolmap.TwoViewGeometryOptions()
            verify.min_num_inliers = int(cfg.min_inliers)
            verify.ransac.random_seed = 0
            t0 = time.perf_counter()
            if pair_names:
                pycolmap.match_image_pairs(db, matching_options=matching, pairing_options=pairing,
                                           verification_options=verify, device=pycolmap.Device.cpu)  # fmt: skip
            match_s = time.perf_counter() - t0
            database = pycolmap.Database.open(db)
            try:
                keypoints = {im.name: database.num_keypoints_for_image(im.image_id) for im in database.read_all_images()}
                _, geometries = database.read_two_view_geometries()
                inliers = [int(g.inlier_matches.shape[0]) for g in geometries]
                # a pair is verified when COLMAP kept at least min_inliers geometric inliers
                report.update(n_verified_pairs=int(sum(n >= cfg.min_inliers for n in inliers)),
                              n_inlier_matches=int(sum(n for n in inliers if n >= cfg.min_inliers)))  # fmt: skip
                rec = pycolmap.Reconstruction()
                camera = database.read_all_cameras()[0]
                rec.add_camera_with_trivial_rig(camera)
                for im in database.read_all_images():
                    vm = entries[im.name][1]
                    img = pycolmap.Image(name=im.name, camera_id=camera.camera_id, image_id=im.image_id)
                    img.points2D = pycolmap.Point2DList(
                        [pycolmap.Point2D(xy) for xy in database.read_keypoints(im.image_id)[:, :2].astype(np.float64)])
                    rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(pycolmap.Rotation3d(vm[:3, :3]), vm[:3, 3]))
            finally:
                database.close()
            options = pycolmap.IncrementalPipelineOptions()
            options.min_num_matches = int(cfg.min_inliers)
            options.num_threads = 1
            options.random_seed = 0
            options.max_focal_length_ratio = 100.0
            tri = options.triangulation
            tri.random_seed = 0
            tri.max_focal_length_ratio = 100.0
            tri.ignore_two_view_tracks = cfg.min_track_length > 2
            tri.merge_max_reproj_error = tri.complete_max_reproj_error = float(cfg.max_reproj_error_px)
            t0 = time.perf_counter()
            (tmp / "sparse").mkdir(exist_ok=True)
            rec = pycolmap.triangulate_points(rec, db, images, tmp / "sparse", options=options) if pair_names else rec
            tri_s = time.perf_counter() - t0
        kept = [p for _, p in sorted(rec.points3D.items()) if p.track.length() >= cfg.min_track_length
                and p.error <= cfg.max_reproj_error_px]  # fmt: skip
        # a point outside the sphere the cameras frame cannot be the target they imaged: nearly
        # parallel rays of a narrow pair triangulate far along them (at seed 2 of the study, 14 m out)
        bound = framing_radius([coarse, *captures])
        pts = [p for p in kept if float(np.linalg.norm(p.xyz)) <= bound]
        report.update(framing_radius_m=bound, n_outside_framing=len(kept) - len(pts))
        xyz = np.asarray([p.xyz for p in pts], np.float64).reshape(-1, 3)
        rgb = np.asarray([p.color for p in pts], np.float64).reshape(-1, 3) / 255.0
        tracks = np.asarray([p.track.length() for p in pts], int)
        errors = np.asarray([p.error for p in pts], float)
        centres = {name: -vm[:3, :3].T @ vm[:3, 3] for name, (_, vm, _) in entries.items()}
        dirs = np.zeros_like(xyz)
        for m, p in enumerate(pts):
            seen = np.mean([centres[rec.image(el.image_id).name] for el in p.track.elements], axis=0) - xyz[m]
            dirs[m] = seen / max(np.linalg.norm(seen), 1e-12)
        per_capture = [keypoints.get(n, 0) for n in cap_names]
    finally:
        if work is None:
            shutil.rmtree(tmp, ignore_errors=True)
    report.update(
        n_points=int(len(xyz)),
        keypoints_per_capture={"median": float(np.median(per_capture)) if per_capture else 0.0,
                               "mean": float(np.mean(per_capture)) if per_capture else 0.0,
                               "zero": int(sum(k == 0 for k in per_capture))},
        track_length={"median": float(np.median(tracks)) if len(tracks) else 0.0,
                      "mean": float(tracks.mean()) if len(tracks) else 0.0},
        reprojection_error_px={"median": float(np.median(errors)) if len(errors) else 0.0,
                               "mean": float(errors.mean()) if len(errors) else 0.0},
        seconds={"extract": extract_s, "match": match_s, "triangulate": tri_s,
                 "total": time.perf_counter() - t_start},
        pycolmap=pycolmap.__version__,
    )  # fmt: skip
    return SfMPoints(xyz.astype(np.float32), rgb.astype(np.float32), dirs.astype(np.float32), tracks, errors, report)


def write_points(out: Path, sfm: SfMPoints) -> None:
    """:data:`SFM_POINTS_FILE` (ASCII PLY: x y z, red green blue, track length, error) and
    :data:`SFM_REPORT_FILE` in ``out``; the report's ``seconds`` are left out (a rerun gives the
    same bytes; the stage puts its times in ``timings.json``)."""
    from splatrl.core.io import write_json

    out = Path(out)
    rgb = np.clip(np.rint(sfm.colors * 255.0), 0, 255).astype(int)
    lines = ["ply", "format ascii 1.0", f"element vertex {len(sfm.points)}", "property float x", "property float y",
             "property float z", "property uchar red", "property uchar green", "property uchar blue",
             "property int track_length", "property float error", "end_header"]  # fmt: skip
    lines += [f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {c[0]} {c[1]} {c[2]} {t} {e:.4f}"
              for p, c, t, e in zip(sfm.points, rgb, sfm.track_lengths, sfm.errors)]  # fmt: skip
    (out / SFM_POINTS_FILE).write_text("\n".join(lines) + "\n")
    write_json(out / SFM_REPORT_FILE, {k: v for k, v in sfm.report.items() if k != "seconds"})


def read_points(path: Path) -> np.ndarray:
    """The x, y, z [M,3] of a :data:`SFM_POINTS_FILE`."""
    text = Path(path).read_text().splitlines()
    end = text.index("end_header")
    rows = [line.split()[:3] for line in text[end + 1:] if line.strip()]
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)
