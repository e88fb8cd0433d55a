"""Figure 2 equivalent (orbit with Sun contexts and eclipse arc) and a contact sheet of images."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from splatrl.orbit import R_EARTH, orbit_radius  # noqa: E402
from splatrl.orbit.sun import eclipse_intervals  # noqa: E402
from splatrl.render.dataset import transforms_file  # noqa: E402


def plot_orbit_contexts(meta: dict, path: Path) -> None:
    """Orbit (to scale) with the Sun-context locations, eclipse arc and the Sun direction."""
    orbit = meta["orbit"]
    lam = np.radians(orbit["sun_longitude_deg"])
    beta = np.radians(orbit["sun_elevation_deg"])
    r = orbit_radius(orbit["altitude_m"]) / 1e3
    re = R_EARTH / 1e3
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    ax.add_patch(plt.Circle((0, 0), re, color="#3b6ea5", alpha=0.8, zorder=1))
    # Shadow cylinder behind Earth (anti-Sun side).
    anti = -np.array([np.cos(lam), np.sin(lam)])
    perp = np.array([-anti[1], anti[0]])
    L = 1.35 * r
    poly = np.array([perp * re, perp * re + anti * L, -perp * re + anti * L, -perp * re])
    ax.add_patch(plt.Polygon(poly, color="0.2", alpha=0.25, zorder=0, label="Earth shadow"))
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(r * np.cos(th), r * np.sin(th), color="0.4", lw=1.0, zorder=2)
    ecl = eclipse_intervals(orbit["altitude_m"], lam, beta)
    if ecl is not None:
        te = np.linspace(ecl[0], ecl[1], 200)
        ax.plot(r * np.cos(te), r * np.sin(te), color="k", lw=4, zorder=3, label="eclipse arc")
    for c in meta["sun_contexts"]:
        nu = c["true_anomaly"]
        x, y = r * np.cos(nu), r * np.sin(nu)
        ax.scatter(x, y, s=42, zorder=4, color="0.15" if c["eclipse"] else "#f2a900", edgecolor="k", lw=0.6)
        ax.annotate(str(c["index"]), (x, y), xytext=(1.09 * x, 1.09 * y), ha="center", va="center", fontsize=7)
    ax.scatter([], [], color="#f2a900", edgecolor="k", label="lit context (training images)")
    ax.scatter([], [], color="0.15", edgecolor="k", label="eclipsed context")
    sun = np.array([np.cos(lam), np.sin(lam)])
    ax.annotate("", xy=1.45 * r * sun, xytext=1.15 * r * sun, arrowprops=dict(arrowstyle="<-", color="#f2a900", lw=2))
    ax.text(*(1.5 * r * sun), "Sun", color="#b07a00", ha="center", va="center")
    n_ecl = sum(c["eclipse"] for c in meta["sun_contexts"])
    ax.set_title(
        f"{len(meta['sun_contexts'])} Sun contexts on a {orbit['altitude_m'] / 1e3:.0f} km circular orbit "
        f"({n_ecl} in eclipse)",
        fontsize=10,
    )
    ax.set_aspect("equal")
    lim = 1.65 * r
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("inertial X [km]")
    ax.set_ylabel("inertial Y [km]")
    ax.legend(loc="lower left", fontsize=7, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_contact_sheet(dataset_dir: Path, path: Path, split: str = "train", n: int = 24, cols: int = 6) -> None:
    """A grid of ``n`` images of one split, evenly picked, labelled with context and cone flag."""
    dataset_dir = Path(dataset_dir)
    frames = json.loads((dataset_dir / transforms_file(split)).read_text())["frames"]
    pick = np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int)
    rows = int(np.ceil(len(pick) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(1.6 * cols, 1.75 * rows))
    for ax in np.atleast_1d(axes).ravel():
        ax.axis("off")
    for ax, i in zip(np.atleast_1d(axes).ravel(), pick):
        fr = frames[i]
        ax.imshow(Image.open(dataset_dir / fr["file_path"]))
        v = fr["view_dir"]
        lat = np.degrees(np.arcsin(np.clip(v[2], -1, 1)))
        lon = np.degrees(np.arctan2(v[1], v[0]))
        tag = " cone" if fr["in_cone"] else ""
        ax.set_title(f"ctx {fr['context']} ({lat:+.0f},{lon:+.0f}){tag}", fontsize=6)
    fig.suptitle(f"{split} images (context, view lat/lon in deg)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
