"""Stage ``figures``: the paper's Figures 3–7 equivalents (PNG and PDF) and ``figures.json``."""

from __future__ import annotations

import json
from pathlib import Path

from splatrl.core.io import write_json
from splatrl.design import CAPTURE_SOURCES, MODELS, figure_roles, is_control_model
from splatrl.env.config import CoverageConfig, EnvConfig

GRID_ROLES = {n: f"psnr_grid_{n}" for n, m in sorted(((n, m) for n, m in MODELS.items() if m.psnr_grid),
                                                      key=lambda nm: is_control_model(nm[1]))}  # fmt: skip
"""Models with a PSNR grid on the lattice -> input role (:data:`splatrl.design.MODELS`)."""
ROLLOUT_ROLES = {s.figure: job for job, s in CAPTURE_SOURCES.items() if s.figure}
"""Trajectories drawn in Figs. 3-6 -> input role."""
OPTIONAL_ROLES = figure_roles()[1]
"""The controls (and their models' grids) may be left out; the figures then show the policies only."""


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``figures``: Figs. 3–7 of the two policies (and the random control) from their folders.

    Reads ``cfg["env"]`` (``r_inspect_m``: the sphere drawn in the 3-D trajectories) and
    ``cfg["coverage"]`` (the waypoint rule, re-applied to the captures as a check). ``inputs``:
    the PSNR-grid folders of :data:`GRID_ROLES`, the rollout folders of :data:`ROLLOUT_ROLES`,
    ``control_random`` (a control folder) and ``dataset`` (``meta.json``: withheld cone).
    Writes fig3_coverage, fig4_splatrl_1, fig4b_splatrl_geo, fig5_splatrl_2, fig6_illumination, fig7_psnr_change and
    fig7_psnr_change_contexts as .png and .pdf, and ``figures.json`` (the numbers behind them).
    """
    from splatrl.plots.paper import load_rollout, make_figures
    from splatrl.reward.evaluate import load_psnr_grid

    required = [*GRID_ROLES.values(), *ROLLOUT_ROLES.values(), "dataset"]
    missing = [r for r in required if r not in OPTIONAL_ROLES and inputs.get(r) is None]
    if missing:
        raise ValueError(f"figures: input role(s) {missing} missing")
    meta_path = Path(inputs["dataset"]) / "meta.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"{meta_path} not found: the dataset folder is incomplete")
    grids = {k: load_psnr_grid(inputs[r]) for k, r in GRID_ROLES.items() if inputs.get(r) is not None}
    rollouts = {k: load_rollout(inputs[r], k) for k, r in ROLLOUT_ROLES.items()}
    if inputs.get("control_random") is not None:
        rollouts["random"] = load_rollout(inputs["control_random"], "random", dynamics=False)
    doc = make_figures(
        grids, rollouts, json.loads(meta_path.read_text()), EnvConfig.from_dict(cfg["env"]).r_inspect_m,
        CoverageConfig.from_dict(cfg["coverage"]), Path(out),
    )  # fmt: skip
    write_json(Path(out) / "figures.json", doc)
