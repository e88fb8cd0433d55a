"""Stage ``control``: ``random-31``, a capture set without a policy and without dynamics.

31 view directions uniform over the full sphere and true anomalies uniform over the lit part of
the orbit (seeded by the config's ``seed``), kept only when at least ``env.novelty_deg`` from every
earlier one, as a policy's successful captures are. It answers whether either policy beats 31
arbitrary extra images; every output labels it a control (``kind: random``), with no trajectory
and zero ΔV. Inputs: ``gs`` (pre-capture PSNR), ``target``, ``dataset``. Outputs: the capture set
(:mod:`splatrl.rl.captures`) and ``metrics.json``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from splatrl.core.io import write_json
from splatrl.env.config import CoverageConfig, EnvConfig
from splatrl.orbit.config import OrbitConfig
from splatrl.orbit.sun import in_eclipse, sun_direction_body
from splatrl.rl.captures import WAYPOINTS_FILE, capture_set_summary, write_capture_set

KINDS = ("random",)


def random_views(n: int, novelty_deg: float, orbit: OrbitConfig, seed: int, max_draws: int = 100_000) -> pd.DataFrame:
    """``n`` mutually novel uniform view directions with uniform lit true anomalies: columns
    true_anomaly [rad], view_x..z, sun_x..z (body frame)."""
    rng = np.random.default_rng([int(seed), 31])
    cos_novel = math.cos(math.radians(novelty_deg))
    views, nus = [], []
    for _ in range(max_draws):
        if len(views) == n:
            break
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        nu = rng.uniform(0.0, 2 * math.pi)
        if in_eclipse(nu, orbit.altitude_m, orbit.sun_longitude, orbit.sun_elevation):
            continue
        if views and float(np.max(np.asarray(views) @ v)) > cos_novel:
            continue
        views.append(v)
        nus.append(nu)
    if len(views) < n:
        raise RuntimeError(f"control: found only {len(views)} of {n} mutually novel views ({novelty_deg} deg) in {max_draws} draws")
    views, nus = np.asarray(views), np.asarray(nus)
    suns = sun_direction_body(nus, orbit.sun_longitude, orbit.sun_elevation)
    return pd.DataFrame({"true_anomaly": nus, "view_x": views[:, 0], "view_y": views[:, 1], "view_z": views[:, 2],
                         "sun_x": suns[:, 0], "sun_y": suns[:, 1], "sun_z": suns[:, 2]})  # fmt: skip


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    from splatrl.gs.model import MODEL_FILE, GaussianModel
    from splatrl.target import load_target

    kind = cfg["variant"]["kind"]
    if kind not in KINDS:
        raise ValueError(f"control: variant kind must be one of {KINDS}, got {kind!r}")
    ecfg = EnvConfig.from_dict(cfg.get("env"))
    seed = int(cfg["seed"])
    caps = random_views(ecfg.budget, ecfg.novelty_deg, OrbitConfig.from_dict(cfg.get("orbit")), seed)
    caps = caps.assign(step=np.arange(len(caps)), delta_v_used=0.0, forced=0)
    out = Path(out)
    gs = GaussianModel.load(Path(inputs["gs"]) / MODEL_FILE)
    table = write_capture_set(out, caps, load_target(inputs["target"]), cfg.get("render") or {}, Path(inputs["dataset"]), gs,
                              CoverageConfig.from_dict(cfg.get("coverage")))  # fmt: skip
    write_json(out / "metrics.json", {
        "kind": kind, "iteration": 1, "seed": seed, "label": "control: random views, no dynamics, no policy",
        "delta_v_used": 0.0, "delta_v_total": 0.0, "event": "", **capture_set_summary(table, pd.read_csv(out / WAYPOINTS_FILE)),
    })  # fmt: skip
