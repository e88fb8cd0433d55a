"""Training curves of the inspection policies (sMDP PPO)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

PANELS = (("return", "episode return"), ("captures", "successful captures"), ("delta_v", "ΔV used [m/s]"),
          ("orbits", "episode duration [orbits]"))  # fmt: skip
EVENT_COLUMNS = ("event_budget", "event_time_limit", "event_escape", "event_collision")


def plot_training_curves(curves: dict[str, pd.DataFrame], path: Path, title: str) -> None:
    """Panels of mean episode return, captures, ΔV, duration and the share of episodes ending by
    each event, against env steps, one line per policy (``curves``: label → :data:`CURVE_COLUMNS`
    table of :mod:`splatrl.rl.train`)."""
    fig, axes = plt.subplots(1, len(PANELS) + 1, figsize=(4.0 * (len(PANELS) + 1), 3.4))
    for label, curve in curves.items():
        for ax, (col, name) in zip(axes, PANELS):
            ax.plot(curve["timesteps"], curve[col], label=label)
            ax.set_title(name)
        total = curve[list(EVENT_COLUMNS)].sum(axis=1).clip(lower=1)
        for ev, style in zip(EVENT_COLUMNS, ("-", "--", ":", "-.")):
            axes[-1].plot(curve["timesteps"], curve[ev] / total, style, label=f"{label}: {ev[6:]}")
    axes[-1].set_title("episodes ending by")
    axes[-1].set_ylim(-0.02, 1.02)
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].legend(fontsize=6)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_training_curve(curve: pd.DataFrame, path: Path, title: str) -> None:
    """:func:`plot_training_curves` of one policy."""
    plot_training_curves({"policy": curve}, path, title)
