"""Stage ``figures``: the paper's Figures 3–7 equivalents (PNG and PDF) and ``figures.json``.

The numbers come from :mod:`splatrl.reward.psnr_change` (ΔPSNR per view direction) and
:mod:`splatrl.rl.rollouts` (what each rollout's captures show); :mod:`splatrl.plots.paper` draws.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from splatrl.core.io import write_json
from splatrl.design import (CAPTURE_SOURCES, MODELS, Policy, chain, figure_roles, images_label, is_control_model,
                            model_images, trajectories)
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
"""Fig. 7's label of each model (``{images}``: the images it was refined on at the configured budget)."""
ROLLOUT_ROLES = {s.drawn.key: job for job, s in trajectories().items() if s.is_policy}
"""Trajectories drawn in Figs. 3-6 -> input role (:attr:`splatrl.design.CaptureSource.drawn`)."""
CONTROL_ROLES = {s.drawn.key: job for job, s in trajectories().items() if not s.is_policy}
"""Controls drawn in Fig. 6 when given (no dynamics) -> input role."""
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
    for k, r in CONTROL_ROLES.items():
        if inputs.get(r) is not None:
            rollouts[k] = load_rollout(inputs[r], k, dynamics=False, coverage=rule)
    return grids, rollouts, read_meta(inputs["dataset"])


def draw_figures(grids: dict, rollouts: dict, deltas: dict, cone, r_inspect_m: float, out: Path,
                 budget: int) -> tuple[list, dict]:
    """Draw Figs. 3–7 into ``out``: (file names, the colour limits and Sun contexts they used).

    ``grids``: PSNR-grid tables (``coarse``, ``splatrl_31``, ...); ``rollouts``: by the figure key
    of each drawn capture source (:attr:`splatrl.design.CaptureSource.drawn`: the policies with
    trajectories, the controls when given); ``deltas``: model -> its
    :func:`~splatrl.reward.psnr_change.delta_psnr` table; ``cone``: (axis [3], half angle [deg]);
    ``budget``: images per capture set (Fig. 7's labels). Each policy with a figure stem gets its
    figure, drawn with the rollouts it continues; Fig. 6 shows every drawn set.
    """
    from splatrl.plots.paper import (TRAJ_COLORS, Series, delta_limit, pick_contexts, plot_illumination,
                                     plot_policy_figure, plot_psnr_change, plot_psnr_change_contexts, psnr_limits)
    from splatrl.reward.psnr_change import lit_contexts, mean_psnr_per_view, per_view_mean
    from splatrl.rl.rollouts import best_capture, waypoint_classes

    files: list[str] = []
    coarse_dirs, coarse_psnr = mean_psnr_per_view(grids["coarse"])
    drawn = {j: s for j, s in trajectories().items() if s.drawn.key in rollouts}
    for job, s in sorted(((j, s) for j, s in drawn.items() if s.drawn.stem), key=lambda js: js[1].drawn.stem):
        links = [CAPTURE_SOURCES[j] for j in chain(job)]
        group = [rollouts[c.drawn.key] for c in links]
        maps = [("the coarse model's PSNR map", coarse_dirs, coarse_psnr, list(range(len(links))))]
        for i, c in enumerate(links[1:], start=1):  # a continuing policy's reward: its model's PSNR map
            maps.append((c.drawn.map_title, *mean_psnr_per_view(grids[c.make.model]), [i]))
        counts = " + ".join(str(len(r.captures)) for r in group)
        files += plot_policy_figure(group, waypoint_classes(group), maps, out / s.drawn.stem,
                                    f"{s.drawn.title} ({counts} captures)", r_inspect_m)  # fmt: skip

    series = []
    for job, s in drawn.items():
        r = rollouts[s.drawn.key]
        offset = sum(len(rollouts[CAPTURE_SOURCES[j].drawn.key].captures) for j in chain(job)[:-1])
        color = s.drawn.color or TRAJ_COLORS[(s.make.iteration if isinstance(s.make, Policy) else 1) - 1]
        row = best_capture(r)
        series.append(Series(s.drawn.curve, r, offset, color, s.drawn.linestyle, row,
                             None if row is None else r.image(row)))  # fmt: skip
    files += plot_illumination(series, out / "fig6_illumination")

    names = list(deltas)
    images = {n: model_images(MODELS[n], budget) for n in names}
    mean_maps = {images_label(MODEL_LABELS[n], images[n]): per_view_mean(deltas[n], "dpsnr") for n in names}
    vlim = delta_limit([d for _, d in mean_maps.values()])
    files += plot_psnr_change(mean_maps, out / "fig7_psnr_change", vlim, cone)
    contexts = pick_contexts(lit_contexts(deltas[names[0]]))
    ctx_tables = {images_label(MODELS[n].panel or MODEL_LABELS[n], images[n]): deltas[n] for n in names}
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
    the control folders of :data:`CONTROL_ROLES` (optional) and ``dataset`` (``meta.json``: withheld cone).
    Writes the figure of every drawn policy (its :attr:`~splatrl.design.Trajectory.stem`: fig3_coverage, fig4_splatrl_1,
    fig4b_splatrl_geo, fig5_splatrl_2), fig6_illumination, fig7_psnr_change and
    fig7_psnr_change_contexts as .png and .pdf, and :data:`FIGURES_FILE` (the numbers behind them).
    """
    from splatrl.reward.psnr_change import delta_psnr

    ecfg, cov = EnvConfig.from_dict(cfg["env"]), CoverageConfig.from_dict(cfg["coverage"])
    grids, rollouts, meta = load_inputs(inputs, cov)
    cone = (np.asarray(meta["cone_axis"], float), float(meta["cone_half_angle_deg"]))
    deltas = {n: delta_psnr(grids[n], grids["coarse"], n) for n in GRID_NAMES if n in grids}
    out = Path(out)
    files, shown = draw_figures(grids, rollouts, deltas, cone, ecfg.r_inspect_m, out, ecfg.budget)
    write_json(out / FIGURES_FILE, figures_doc(grids, rollouts, deltas, cone, files, shown))
