"""Stage ``figures``: the paper's Figures 3–7 equivalents (PNG and PDF) and ``figures.json``.

The numbers come from :mod:`splatrl.reward.psnr_change` (ΔPSNR per view direction) and
:mod:`splatrl.rl.rollouts` (what each rollout's captures show); :mod:`splatrl.plots.paper` draws.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from splatrl.core.io import write_json
from splatrl.design import CAPTURE_SOURCES, MODELS, figure_roles, is_control_model
from splatrl.env.config import CoverageConfig, EnvConfig
from splatrl.render.dataset import META_FILE, read_meta

FIGURES_FILE = "figures.json"
"""The numbers behind the figures (:func:`figures_doc`)."""
GRID_ROLES = {n: f"psnr_grid_{n}" for n, m in sorted(((n, m) for n, m in MODELS.items() if m.psnr_grid),
                                                      key=lambda nm: is_control_model(nm[1]))}  # fmt: skip
"""Models with a PSNR grid on the lattice -> input role (:data:`splatrl.design.MODELS`)."""
GRID_NAMES = tuple(sorted((n for n, m in MODELS.items() if m.psnr_grid and m.captures),
                          key=lambda n: is_control_model(MODELS[n])))  # fmt: skip
"""Refined models compared with the coarse one in Fig. 7 (random_31 is the control, optional)."""
MODEL_LABELS = {n: MODELS[n].short for n in GRID_NAMES}
ROLLOUT_ROLES = {s.figure: job for job, s in CAPTURE_SOURCES.items() if s.figure}
"""Trajectories drawn in Figs. 3-6 -> input role."""
OPTIONAL_ROLES = figure_roles()[1]
"""The controls (and their models' grids) may be left out; the figures then show the policies only."""
NOTE = ("ΔPSNR = PSNR_model − PSNR_coarse [dB] per (lit Sun context, view); per view the mean over "
        "lit contexts; sphere/cone means are means over the lattice's view directions (equal-area). "
        "In cone: angle to cone_axis <= cone_half_angle_deg. Lit fraction and brightness are of the "
        "target pixels of each captured image; waypoints_initial / waypoints_final count the coverage "
        "waypoints the coarse views and then the captures inspect under the config's coverage rule, "
        "the same rule for every kind of capture set.")  # fmt: skip


def load_inputs(inputs: dict[str, Path], cov: CoverageConfig) -> tuple[dict, dict, dict]:
    """(PSNR-grid tables by model name, rollouts by figure key with their waypoints under ``cov``,
    the dataset's meta) of the stage's inputs; the controls of :data:`OPTIONAL_ROLES` may be absent
    (``random``: the control folder)."""
    from splatrl.reward.evaluate import load_psnr_grid
    from splatrl.rl.rollouts import load_rollout

    required = [*GRID_ROLES.values(), *ROLLOUT_ROLES.values(), "dataset"]
    missing = [r for r in required if r not in OPTIONAL_ROLES and inputs.get(r) is None]
    if missing:
        raise ValueError(f"figures: input role(s) {missing} missing")
    meta_path = Path(inputs["dataset"]) / META_FILE
    if not meta_path.exists():
        raise FileNotFoundError(f"{meta_path} not found: the dataset folder is incomplete")
    grids = {k: load_psnr_grid(inputs[r]) for k, r in GRID_ROLES.items() if inputs.get(r) is not None}
    rule = (Path(inputs["dataset"]), cov)
    rollouts = {k: load_rollout(inputs[r], k, coverage=rule) for k, r in ROLLOUT_ROLES.items()}
    if inputs.get("control_random") is not None:
        rollouts["random"] = load_rollout(inputs["control_random"], "random", dynamics=False, coverage=rule)
    return grids, rollouts, read_meta(inputs["dataset"])


def draw_figures(grids: dict, rollouts: dict, deltas: dict, cone, r_inspect_m: float, out: Path) -> tuple[list, dict]:
    """Draw Figs. 3–7 into ``out``: (file names, the colour limits and Sun contexts they used).

    ``grids``: PSNR-grid tables (``coarse``, ``splatrl_31``, ...); ``rollouts``: ``coverage``,
    ``splatrl_1``, ``splatrl_2`` (with trajectories), optionally ``splatrl_geo`` (Fig. 4b and a
    series of Fig. 6) and ``random`` (the control); ``deltas``: model -> its
    :func:`~splatrl.reward.psnr_change.delta_psnr` table; ``cone``: (axis [3], half angle [deg]).
    """
    from splatrl.plots.paper import (TRAJ_COLORS, Series, delta_limit, pick_contexts, plot_illumination,
                                     plot_policy_figure, plot_psnr_change, plot_psnr_change_contexts, psnr_limits)
    from splatrl.reward.psnr_change import lit_contexts, mean_psnr_per_view, per_view_mean
    from splatrl.rl.rollouts import best_capture, waypoint_classes

    def policy_figure(keys, maps, stem, title):
        group = [rollouts[k] for k in keys]
        return plot_policy_figure(group, waypoint_classes(group), maps, out / stem, title, r_inspect_m)

    files: list[str] = []
    coarse_dirs, coarse_psnr = mean_psnr_per_view(grids["coarse"])
    coarse_map = ("the coarse model's PSNR map", coarse_dirs, coarse_psnr)
    cov_r, sp1, sp2 = rollouts["coverage"], rollouts["splatrl_1"], rollouts["splatrl_2"]
    files += policy_figure(["coverage"], [(*coarse_map, [0])], "fig3_coverage",
                           f"Coverage policy ({len(cov_r.captures)} captures)")  # fmt: skip
    files += policy_figure(["splatrl_1"], [(*coarse_map, [0])], "fig4_splatrl_1",
                           f"Splat-RL, one trajectory ({len(sp1.captures)} captures)")  # fmt: skip
    if "splatrl_geo" in rollouts:
        files += policy_figure(["splatrl_geo"], [(*coarse_map, [0])], "fig4b_splatrl_geo",
                               f"Splat-RL, geometric reward ({len(rollouts['splatrl_geo'].captures)} captures)")  # fmt: skip
    sp31_dirs, sp31_psnr = mean_psnr_per_view(grids["splatrl_31"])
    files += policy_figure(
        ["splatrl_1", "splatrl_2"],
        [(*coarse_map, [0, 1]),
         ("the Splat-RL-31 model's PSNR map\n(the second trajectory's reward)", sp31_dirs, sp31_psnr, [1])],
        "fig5_splatrl_2", f"Splat-RL, two trajectories ({len(sp1.captures)} + {len(sp2.captures)} captures)",
    )  # fmt: skip

    curves = [("coverage", cov_r, 0, "tab:blue", "-"), ("Splat-RL, trajectory 1", sp1, 0, TRAJ_COLORS[0], "-"),
              ("Splat-RL, trajectory 2", sp2, len(sp1.captures), TRAJ_COLORS[1], "-")]  # fmt: skip
    if "splatrl_geo" in rollouts:
        curves.append(("Splat-RL, geometric reward", rollouts["splatrl_geo"], 0, "tab:green", "-"))
    if "random" in rollouts:
        curves.append(("random (control, ignores dynamics)", rollouts["random"], 0, "0.45", "--"))
    series = []
    for label, r, offset, color, ls in curves:
        row = best_capture(r)
        series.append(Series(label, r, offset, color, ls, row, None if row is None else r.image(row)))
    files += plot_illumination(series, out / "fig6_illumination")

    names = list(deltas)
    mean_maps = {MODEL_LABELS[n]: per_view_mean(deltas[n], "dpsnr") for n in names}
    vlim = delta_limit([d for _, d in mean_maps.values()])
    files += plot_psnr_change(mean_maps, out / "fig7_psnr_change", vlim, cone)
    contexts = pick_contexts(lit_contexts(deltas[names[0]]))
    ctx_tables = {MODEL_LABELS[n].replace(" (2 trajectories)", ""): deltas[n] for n in names}
    vlim_ctx = delta_limit([t["dpsnr"].to_numpy() for t in deltas.values()])
    files += plot_psnr_change_contexts(ctx_tables, contexts, out / "fig7_psnr_change_contexts", vlim_ctx, cone)
    return files, {"fig7_contexts": contexts, "delta_psnr_color_limit_db": vlim,
                   "delta_psnr_color_limit_per_context_db": vlim_ctx,
                   "psnr_color_limits_db": list(psnr_limits([coarse_psnr]))}  # fmt: skip


def figures_doc(grids: dict, rollouts: dict, deltas: dict, cone, files: list, shown: dict) -> dict:
    """The ``figures.json`` document: the drawn ``files``, the PSNR change
    (:func:`~splatrl.reward.psnr_change.psnr_change_summary`), each rollout's summary
    (:func:`~splatrl.rl.rollouts.rollout_summary`), the lattice and cone, and the colour limits and
    contexts ``shown`` (:func:`draw_figures`)."""
    from splatrl.reward.psnr_change import in_cone, lit_contexts, mean_psnr_per_view, psnr_change_summary
    from splatrl.rl.rollouts import rollout_summary

    coarse_dirs, _ = mean_psnr_per_view(grids["coarse"])
    return {
        "files": files,
        "psnr": psnr_change_summary(grids, deltas, cone),
        "policies": {k: rollout_summary(r) for k, r in rollouts.items()},
        "n_views": int(len(coarse_dirs)),
        "n_views_in_cone": int(in_cone(coarse_dirs, *cone).sum()),
        "cone_axis": cone[0].tolist(),
        "cone_half_angle_deg": cone[1],
        "lit_contexts": lit_contexts(deltas[next(iter(deltas))]),
        "fig7_contexts": shown["fig7_contexts"],
        "delta_psnr_color_limit_db": shown["delta_psnr_color_limit_db"],
        "delta_psnr_color_limit_per_context_db": shown["delta_psnr_color_limit_per_context_db"],
        "psnr_color_limits_db": shown["psnr_color_limits_db"],
        "note": NOTE,
    }


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage ``figures``: Figs. 3–7 of the two policies (and the random control) from their folders.

    Reads ``cfg["env"]`` (``r_inspect_m``: the sphere drawn in the 3-D trajectories) and
    ``cfg["coverage"]`` (the waypoint rule, re-applied to the captures as a check). ``inputs``:
    the PSNR-grid folders of :data:`GRID_ROLES`, the rollout folders of :data:`ROLLOUT_ROLES`,
    ``control_random`` (a control folder) and ``dataset`` (``meta.json``: withheld cone).
    Writes fig3_coverage, fig4_splatrl_1, fig4b_splatrl_geo, fig5_splatrl_2, fig6_illumination, fig7_psnr_change and
    fig7_psnr_change_contexts as .png and .pdf, and :data:`FIGURES_FILE` (the numbers behind them).
    """
    from splatrl.reward.psnr_change import delta_psnr

    r_inspect_m, cov = EnvConfig.from_dict(cfg["env"]).r_inspect_m, CoverageConfig.from_dict(cfg["coverage"])
    grids, rollouts, meta = load_inputs(inputs, cov)
    cone = (np.asarray(meta["cone_axis"], float), float(meta["cone_half_angle_deg"]))
    deltas = {n: delta_psnr(grids[n], grids["coarse"], n) for n in GRID_NAMES if n in grids}
    out = Path(out)
    files, shown = draw_figures(grids, rollouts, deltas, cone, r_inspect_m, out)
    write_json(out / FIGURES_FILE, figures_doc(grids, rollouts, deltas, cone, files, shown))
