"""Small synthetic stage folders for plot tests: rollout/control folders and PSNR grids.

The rollout folder format is the one of the ``rollout`` stage (captures.csv, trajectory.csv,
decisions.csv, metrics.json, images/); the values are made up but shaped like
real ones: a bounded HCW relative orbit sampled every 10 s, captures along it, a 24-context
PSNR grid on a Fibonacci lattice with NaN PSNR in eclipse.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image

MEAN_MOTION = 1.1313e-3  # [rad/s], 400 km circular orbit
N_CONTEXTS = 24
ECLIPSE_CONTEXTS = (10, 11, 12, 13, 14)
N_VIEWS = 40


def sun_body(nu: np.ndarray) -> np.ndarray:
    """Body-frame Sun direction [..., 3] at true anomaly ``nu`` [rad] (Sun in the orbit plane)."""
    nu = np.asarray(nu, float)
    return np.stack([np.cos(nu), -np.sin(nu), np.zeros_like(nu)], axis=-1)


def fib(n: int) -> np.ndarray:
    """Fibonacci lattice [n, 3], z from +1 to -1 (as ``splatrl.render.camera.fibonacci_sphere``)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def coarse_views(n: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fixture dataset's coarse training views: view directions [n, 3] on a lattice, body-frame
    Sun directions [n, 3] along the orbit and eclipse flags [n] (every fourth view eclipsed)."""
    nu = 2 * np.pi * np.arange(n) / n
    return fib(n), sun_body(nu), np.arange(n) % 4 == 3


def write_dataset_meta(folder: Path) -> dict:
    """``meta.json`` with the keys the figures read (cone along +z, 5/6 of the sphere withheld) and
    the coarse training views' camera record ``transforms_train.json`` (:func:`coarse_views`)."""
    folder.mkdir(parents=True, exist_ok=True)
    nu = 2 * np.pi * np.arange(N_CONTEXTS) / N_CONTEXTS
    meta = {
        "cone_axis": [0.0, 0.0, 1.0],
        "cone_half_angle_deg": float(np.degrees(np.arccos(1 - 2 * 5 / 6))),
        "sun_contexts": [
            {"index": i, "true_anomaly": float(nu[i]), "sun_dir": sun_body(nu[i]).tolist(),
             "eclipse": i in ECLIPSE_CONTEXTS}
            for i in range(N_CONTEXTS)
        ],  # fmt: skip
        "camera_distance": 20.0,
        "target_radius": 0.94,
    }
    (folder / "meta.json").write_text(json.dumps(meta))
    views, suns, eclipse = coarse_views()
    frames = [{"view_dir": v.tolist(), "sun_dir": s.tolist(), "eclipse": bool(e)} for v, s, e in zip(views, suns, eclipse)]
    (folder / "transforms_train.json").write_text(json.dumps({"frames": frames}))
    return meta


def write_psnr_grid(folder: Path, gain_db: float, seed: int) -> pd.DataFrame:
    """A ``psnr_grid.csv``: PSNR = 22 + 6 z-ish + ``gain_db`` inside the cone + noise; NaN in eclipse."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    views = fib(N_VIEWS)
    rows = []
    for c in range(N_CONTEXTS):
        nu = 2 * np.pi * c / N_CONTEXTS
        s = sun_body(nu)
        ecl = c in ECLIPSE_CONTEXTS
        for v, d in enumerate(views):
            p = 30.0 - 6.0 * (d[2] + 1) / 2 + 2.0 * float(d @ s) + gain_db * (d[2] > -0.66) + rng.normal(0, 0.3)
            p = float("nan") if ecl else p
            rows.append({
                "context": c, "true_anomaly": nu, "eclipse": ecl, "sun_x": s[0], "sun_y": s[1], "sun_z": s[2],
                "view": v, "view_x": d[0], "view_y": d[1], "view_z": d[2],
                "mse": float("nan") if ecl else 10 ** (-p / 10), "psnr": p,
                "reward": 0.0 if ecl else float(np.clip((35 - p) / 15, 0, 1)),
            })  # fmt: skip
    table = pd.DataFrame(rows)
    table.to_csv(folder / "psnr_grid.csv", index=False)
    return table


def _image(path: Path, brightness: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.zeros((16, 16, 3), np.uint8)
    img[4:12, 4:12] = int(round(255 * brightness))
    Image.fromarray(img).save(path)


def write_rollout(
    folder: Path, kind: str, seed: int, t0_s: float = 0.0, amp_m: float = 60.0, dynamics: bool = True,
    n_captures: int = 31, iteration: int = 1,
) -> dict:
    """A rollout (``dynamics``) or control folder; returns its tables by file name."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    n = MEAN_MOTION
    duration = 2.0 * 2 * np.pi / n
    t = t0_s + np.arange(0.0, duration, 10.0)
    ph = n * t + rng.uniform(0, 2 * np.pi)
    drift = -0.004 * (t - t0_s)  # slow along-track drift [m], so the path is not one closed ellipse
    pos = np.stack([amp_m * np.cos(ph), -2 * amp_m * np.sin(ph) + drift, 0.8 * amp_m * np.sin(ph + 0.7) + 20.0], axis=1)
    vel = np.gradient(pos, t, axis=0)
    pick = np.linspace(0, len(t) - 1, n_captures).round().astype(int)
    if not dynamics:  # the control draws positions anywhere on the inspection sphere
        d = rng.normal(size=(n_captures, 3))
        cap_pos = 200.0 * d / np.linalg.norm(d, axis=1, keepdims=True)
    else:
        cap_pos = pos[pick]
    rng_m = np.linalg.norm(cap_pos, axis=1)
    view = cap_pos / rng_m[:, None]
    nu = (n * t[pick]) % (2 * np.pi)
    sun = sun_body(nu)
    lit = rng.uniform(0.05, 0.95, n_captures)
    bright = 0.6 * lit + rng.uniform(0, 0.1, n_captures)
    images = [f"images/capture_{i:03d}.png" for i in range(n_captures)]
    for rel, b in zip(images, bright):
        _image(folder / rel, float(b))
    captures = pd.DataFrame({
        "index": np.arange(n_captures), "step": 3 * np.arange(n_captures) + 1, "time_s": t[pick],
        "true_anomaly": nu, "x": cap_pos[:, 0], "y": cap_pos[:, 1], "z": cap_pos[:, 2], "range_m": rng_m,
        "view_x": view[:, 0], "view_y": view[:, 1], "view_z": view[:, 2],
        "sun_x": sun[:, 0], "sun_y": sun[:, 1], "sun_z": sun[:, 2],
        "reward_seen": rng.uniform(0, 1, n_captures),
        "delta_v_used": np.cumsum(rng.uniform(0, 0.05, n_captures)) if dynamics else 0.0,
        "forced": 0, "psnr_pre": rng.uniform(18, 30, n_captures), "lit_fraction": lit, "mean_brightness": bright,
        "wing_fraction": rng.uniform(0, 0.3, n_captures), "wing_lit_fraction": rng.uniform(0, 1, n_captures),
        "image": images,
    })  # fmt: skip
    captures.to_csv(folder / "captures.csv", index=False)
    tables = {"captures.csv": captures}
    if dynamics:
        traj = pd.DataFrame({"time_s": t, "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2],
                             "vx": vel[:, 0], "vy": vel[:, 1], "vz": vel[:, 2]})  # fmt: skip
        traj.to_csv(folder / "trajectory.csv", index=False)
        dec = traj.iloc[pick].reset_index(drop=True)
        decisions = pd.DataFrame({
            "step": captures["step"], "time_s": dec["time_s"], "true_anomaly": nu,
            **{k: dec[k] for k in ("x", "y", "z", "vx", "vy", "vz")},
            "dv_x": 0.0, "dv_y": 0.0, "dv_z": 0.0, "tau": 60.0, "reward": 0.1, "event": "",
        })  # fmt: skip
        decisions.to_csv(folder / "decisions.csv", index=False)
        tables |= {"trajectory.csv": traj, "decisions.csv": decisions}
    metrics = {
        "kind": kind, "iteration": iteration, "n_captures": n_captures,
        "delta_v_used": float(captures["delta_v_used"].max()) if dynamics else 0.0,
        "duration_s": float(t[-1] - t[0]) if dynamics else 0.0, "event": "budget",
    }  # fmt: skip
    (folder / "metrics.json").write_text(json.dumps(metrics))
    tables["metrics.json"] = metrics
    return tables


def write_figure_inputs(root: Path) -> dict[str, Path]:
    """Every input folder of the ``figures`` stage under ``root``; returns role → folder."""
    root = Path(root)
    roles = {}
    for i, (name, gain) in enumerate(
        {"coarse": 0.0, "coverage_31": 1.0, "random_31": 0.5, "splatrl_31": 2.0, "splatrl_62": 3.0}.items()
    ):
        roles[f"psnr_grid_{name}"] = root / f"grid_{name}"
        write_psnr_grid(roles[f"psnr_grid_{name}"], gain, seed=10 + i)
    roles["rollout_coverage"] = root / "rollout_coverage"
    write_rollout(roles["rollout_coverage"], "coverage", seed=1)
    roles["rollout_splatrl_1"] = root / "rollout_splatrl_1"
    tab = write_rollout(roles["rollout_splatrl_1"], "splatrl", seed=2, amp_m=40.0)
    roles["rollout_splatrl_2"] = root / "rollout_splatrl_2"
    t_end = float(tab["trajectory.csv"]["time_s"].iloc[-1]) + 10.0
    write_rollout(roles["rollout_splatrl_2"], "splatrl", seed=3, t0_s=t_end, amp_m=80.0, iteration=2)
    roles["rollout_splatrl_geo"] = root / "rollout_splatrl_geo"
    write_rollout(roles["rollout_splatrl_geo"], "splatrl", seed=5, amp_m=55.0)
    roles["rollout_splatrl_fisher"] = root / "rollout_splatrl_fisher"
    write_rollout(roles["rollout_splatrl_fisher"], "splatrl", seed=6, amp_m=65.0)
    roles["control_random"] = root / "control_random"
    write_rollout(roles["control_random"], "random", seed=4, dynamics=False)
    roles["control_fisher_greedy"] = root / "control_fisher_greedy"
    write_rollout(roles["control_fisher_greedy"], "fisher_greedy", seed=7, dynamics=False)
    roles["dataset"] = root / "dataset"
    write_dataset_meta(roles["dataset"])
    return roles
