"""Stage ``table1``: Table 1 (surface metrics of every model beside the paper's rows) and Fig. 8
(depth maps of the coarse and refined models and the ground truth around the withheld panel).

Outputs: table1.csv, table1.md (with a line saying whether the paper's ordering holds),
fig8_depth.png/.pdf, timings.json. Reads ``coverage`` (the rule under which capture_sets.csv counts
the waypoints every capture set inspects).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from splatrl.core.io import write_json, write_timings
from splatrl.core.stagefiles import CAPTURE_SETS_FILE, METRICS_FILE, TABLE1_FILE, read_stage_json
from splatrl.design import CAPTURE_SOURCES, MODELS, images_label, rollout_roles, table1_models
from splatrl.recon.table import ROWS, build_table1, ordering_check, shortfall_note, table1_markdown
from splatrl.render.dataset import read_meta

TABLE1_MD = "table1.md"
"""Table 1 as Markdown with the paper's ordering check (the CSV is :data:`splatrl.core.stagefiles.TABLE1_FILE`)."""
ORDERING_FILE = "ordering.json"
"""Whether the paper's ordering of the rows holds, and the sentence saying so."""
CAPTURE_SETS_MD = "capture_sets.md"
CAPTURE_OVERLAP_FILE = "capture_overlap.csv"
"""Share of one capture set's captures within 15° of another's (rows and columns: the sets)."""

GS_ROWS = {n: f"gs_{n}" for n, m in MODELS.items() if m.fig8}
"""Models drawn in Fig. 8 -> their GS input role."""
FIG8_LABELS = {n: m.fig8 for n, m in MODELS.items() if m.fig8}
"""Models drawn in Fig. 8 -> their panel title (``{images}``: the model's budget of images)."""
FIG8_ALPHA = 0.5  # GS depth pixels with accumulated opacity below this are drawn as background


def _read_json(folder: Path, role: str) -> dict:
    return read_stage_json(Path(folder) / METRICS_FILE, f"the metrics of inputs[{role!r}] = {folder}")


def _rollout(folder: Path, role: str) -> tuple[int, float, int]:
    """(successful captures, ΔV used [m/s], budget) of a rollout or control folder."""
    doc = _read_json(folder, role)
    for key in ("n_captures", "delta_v_used"):
        if key not in doc:
            raise KeyError(f"{Path(folder) / METRICS_FILE} (inputs[{role!r}]) lacks {key!r}")
    n, dv = doc["n_captures"], doc["delta_v_used"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"{Path(folder) / METRICS_FILE}: n_captures must be an integer >= 0, got {n!r}")
    budget = doc.get("budget", n)
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 0:
        raise ValueError(f"{Path(folder) / METRICS_FILE}: budget must be an integer >= 0, got {budget!r}")
    return n, float(dv), budget


def fig8_views(target, meta: dict):
    """Cameras of Fig. 8: both faces of the withheld wing (45° between panel normal and wing axis)
    and a view from beyond its tip; (viewmats, Ks, titles)."""
    from splatrl.recon.shade import panel_normal, wing_view_dirs
    from splatrl.render.camera import look_at

    w = np.asarray(target.wing_axis_vector, dtype=np.float64)
    tip = w / np.linalg.norm(w) + 0.35 * panel_normal(target)
    dirs = [*wing_view_dirs(target)[:2], tip / np.linalg.norm(tip)]
    cams = [look_at(d, float(meta["camera_distance"]), float(meta["target_radius"]), int(meta["width"]),
                    int(meta["height"])) for d in dirs]  # fmt: skip
    return (np.stack([c[0] for c in cams]), np.stack([c[1] for c in cams]),
            ["withheld wing, front", "withheld wing, back", "beyond the withheld tip"])  # fmt: skip


CAPTURE_SETS = {s.label: job for job, s in CAPTURE_SOURCES.items() if s.compared}
"""Capture-set comparison: label -> input role (:data:`splatrl.design.CAPTURE_SOURCES`)."""


def model_captures(rollouts: dict[str, tuple[int, float, int]]) -> dict[str, tuple[int, float, int]]:
    """Table 1 row -> (images, ΔV [m/s], budget) summed over the row's capture sources; the coarse
    model has none (0, 0, 0); the ground-truth floor is left out (no images)."""
    out = {}
    for name, m in table1_models().items():
        if m.kind == "coarse":
            out[name] = (0, 0.0, 0)
        elif m.captures:
            parts = [rollouts[c] for c in m.captures]
            out[name] = (sum(p[0] for p in parts), sum(p[1] for p in parts), sum(p[2] for p in parts))
    return out


def write_capture_comparison(inputs: dict[str, Path], meta: dict, coverage: dict, out: Path) -> None:
    """capture_sets.csv / capture_overlap.csv / capture_sets.md: did the policies look at
    different things (brightness, lit and wing fractions, in-cone share, waypoints under the
    ``coverage`` rule, pairwise 15° overlap)?"""
    from splatrl.env.config import CoverageConfig
    from splatrl.rl.captures import compare_capture_sets

    summary, overlap = compare_capture_sets({k: inputs[r] for k, r in CAPTURE_SETS.items()}, meta["cone_axis"],
                                            float(meta["cone_half_angle_deg"]), Path(inputs["dataset"]),
                                            CoverageConfig.from_dict(coverage))  # fmt: skip
    summary.to_csv(out / CAPTURE_SETS_FILE, index=False, float_format="%.6g")
    overlap.to_csv(out / CAPTURE_OVERLAP_FILE, float_format="%.4g")
    cols = ["set", "n_captures", "n_forced", "in_cone_fraction", "mean_lit_fraction", "mean_brightness",
            "mean_wing_fraction", "mean_wing_lit_fraction", "mean_psnr_pre", "waypoints_final"]  # fmt: skip
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in summary[cols].itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in row) + " |")
    lines += ["", f"Share of the row set's captures within 15° of a capture of the column set:", "",
              "| | " + " | ".join(overlap.columns) + " |", "|" + "---|" * (len(overlap.columns) + 1)]
    for name, row in overlap.iterrows():
        lines.append(f"| {name} | " + " | ".join(f"{v:.2f}" for v in row) + " |")
    (out / CAPTURE_SETS_MD).write_text("\n".join(lines) + "\n")


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    """Stage table1. ``inputs``: ``metrics_<row>`` for every row of :data:`ROWS`, ``gs_<row>`` for
    the models of Fig. 8 (:data:`GS_ROWS`), ``target``, ``dataset``, and the capture folders of
    :func:`splatrl.design.rollout_roles` (metrics.json with n_captures and delta_v_used [m/s])."""
    from splatrl.gs.model import MODEL_FILE, GaussianModel
    from splatrl.plots.recon import plot_fig8
    from splatrl.recon.tsdf import gs_depth_maps, gt_depth_maps
    from splatrl.target import load_target

    t_start = time.perf_counter()
    rollouts = rollout_roles()
    need = [f"metrics_{k}" for k in ROWS] + list(GS_ROWS.values()) + ["target", "dataset", *rollouts]
    missing = [r for r in need if r not in inputs]
    if missing:
        raise KeyError(f"table1 needs inputs {missing}, got {sorted(inputs)}")
    metrics = {k: _read_json(inputs[f"metrics_{k}"], f"metrics_{k}") for k in ROWS}
    captures = model_captures({r: _rollout(inputs[r], r) for r in rollouts})
    table = build_table1(metrics, captures)
    holds, note = ordering_check(table)
    for line in filter(None, [shortfall_note(table)]):
        print(f"warning: {line}", flush=True)
    out = Path(out)
    table.to_csv(out / TABLE1_FILE, index=False, float_format="%.6g")
    (out / TABLE1_MD).write_text(table1_markdown(table, note))

    t0 = time.perf_counter()
    target = load_target(inputs["target"])
    meta = read_meta(inputs["dataset"])
    viewmats, Ks, titles = fig8_views(target, meta)
    w, h = int(meta["width"]), int(meta["height"])
    rows = {}
    for key, role in GS_ROWS.items():
        model = GaussianModel.load(Path(inputs[role]) / MODEL_FILE, device="auto")  # CUDA if the job has it
        label = images_label(FIG8_LABELS[key], captures.get(key, (0, 0.0, 0))[2])
        rows[label], _ = gs_depth_maps(model, viewmats, Ks, w, h, "expected", FIG8_ALPHA)
    rows["Ground truth"] = gt_depth_maps(target, viewmats, Ks, w, h)
    plot_fig8(rows, titles, out / "fig8_depth.png",
              suptitle="Fig. 8: expected depth (α ≥ 0.5) around the withheld panel")  # fmt: skip
    write_json(out / ORDERING_FILE, {"paper_ordering_holds": holds, "note": note})
    write_capture_comparison(inputs, meta, cfg["coverage"], out)
    write_timings(out, {"fig8_s": time.perf_counter() - t0, "stage_s": time.perf_counter() - t_start})
