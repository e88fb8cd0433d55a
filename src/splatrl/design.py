"""The experiment's design in one place: the capture sets, the models built from them, and the
comparisons between models.

Everything that lists models derives from these two tables: the job plan (one refinement, mesh,
metrics and optional PSNR grid per model: :mod:`splatrl.pipeline`), Table 1's rows and labels
(:mod:`splatrl.recon.table`), the inputs of the ``table1`` and ``figures`` stages, the figures'
labels (:mod:`splatrl.plots.paper`), the capture-set comparison and the sweep's paired
comparisons (:mod:`splatrl.stats.seeds`). Adding a model is a row of :data:`MODELS` (plus the code of
any new capture source); ``tests/test_design.py`` adds a dummy row to a copy of the package and
checks that every one of those follows.

This module imports nothing from the package: every layer may read it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CaptureSource:
    """A set of captured images: a policy's rollout or a control's selection (a planned job)."""

    job: str
    """Job name in the plan (``rollout_coverage``, ``control_random``, ...)."""
    label: str
    """Name in the capture-set comparison (``capture_sets.csv``)."""
    figure: str | None = None
    """Key of the trajectory in the figures (Figs. 3-6), or None (not drawn as a trajectory)."""
    compared: bool = True
    """Whether the ``table1`` stage's capture-set comparison includes it."""


CAPTURE_SOURCES: dict[str, CaptureSource] = {
    s.job: s
    for s in [
        CaptureSource("rollout_coverage", "coverage", figure="coverage"),
        CaptureSource("rollout_splatrl_1", "splatrl-1", figure="splatrl_1"),
        CaptureSource("rollout_splatrl_2", "splatrl-2", figure="splatrl_2"),
        CaptureSource("rollout_splatrl_geo", "splatrl-geo", figure="splatrl_geo"),
        CaptureSource("control_random", "random (control)"),
        CaptureSource("control_oracle", "oracle (reference)", compared=False),
    ]
}
"""Every capture set of the experiment, by job name, in the capture-set comparison's order."""


@dataclass(frozen=True)
class Model:
    """A model of the comparison: a GS model refined from the coarse set plus capture sets (or the
    coarse model itself, or the ground-truth floor), with how it is reported."""

    name: str
    """Row key and job-name suffix (``refine_<name>``, ``mesh_<name>``, ``metrics_<name>``)."""
    label: str
    """Its row label in Table 1."""
    short: str | None = None
    """Its label in the figures (Fig. 7) and the PSNR-change tables; None: not in them."""
    captures: tuple[str, ...] = ()
    """Capture sources (:data:`CAPTURE_SOURCES` job names) refined on top of the coarse set, in
    order (``captures_1``, ``captures_2``); empty for the coarse model and the floor."""
    kind: str = "refined"
    """``refined`` (a refine job), ``coarse`` (the coarse GS model) or ``floor`` (the ground-truth
    mesh: no GS model)."""
    table1: bool = True
    """A row of Table 1 (False: measured like the others, compared in the sweep, not tabulated)."""
    psnr_grid: bool = False
    """Whether the model gets a PSNR grid on the reward lattice (the PSNR-change figure, Fig. 7)."""
    fig8: str | None = None
    """Its panel title in Fig. 8 (depth maps around the withheld panel); None: not drawn."""
    paper: tuple[str, float, float, float] | None = None
    """The paper's Table 1 row: (label, Chamfer, HD95, HD), each ÷ the solar-panel span."""
    compare_with: tuple[str, ...] = ()
    """Models B of the sweep's paired comparisons this − B (in the summary's order)."""
    reference_for: tuple[str, ...] = ()
    """Models A of the comparisons A − this with this upper reference (made when the tables carry
    its row)."""

    @property
    def refine_name(self) -> str:
        """The refine job's variant name (``coverage-31``)."""
        return self.name.replace("_", "-")


MODELS: dict[str, Model] = {
    m.name: m
    for m in [
        Model("coarse", "Coarse GS (no refinement)", kind="coarse", psnr_grid=True, fig8="Coarse"),
        Model("coverage_31", "Heuristic coverage (31)", "coverage, 31 images", ("rollout_coverage",),
              psnr_grid=True, fig8="Coverage (31)", paper=("Heuristic coverage", 0.0704, 0.1696, 0.3008),
              compare_with=("random_31",)),
        Model("random_31", "Random control (31)", "random, 31 images (control)", ("control_random",),
              psnr_grid=True),
        Model("splatrl_31", "Splat-RL one trajectory (31)", "Splat-RL, 31 images", ("rollout_splatrl_1",),
              psnr_grid=True, fig8="Splat-RL (31)", paper=("Splat-RL one trajectory", 0.0394, 0.0789, 0.2073),
              compare_with=("coverage_31", "random_31")),
        Model("splatrl_62", "Splat-RL two trajectories (62)", "Splat-RL, 62 images (2 trajectories)",
              ("rollout_splatrl_1", "rollout_splatrl_2"), psnr_grid=True, fig8="Splat-RL (62)",
              paper=("Splat-RL two trajectories", 0.0217, 0.0302, 0.1075), compare_with=("splatrl_31", "random_31")),
        Model("splatrl_geo_31", "Splat-RL geometric reward (31)", "Splat-RL geometric, 31 images",
              ("rollout_splatrl_geo",), fig8="Splat-RL geo (31)", compare_with=("coverage_31", "splatrl_31")),
        Model("gt_floor", "Ground-truth depth floor", kind="floor"),
        Model("oracle_31", "Oracle reference (31)", captures=("control_oracle",), table1=False,
              reference_for=("splatrl_31", "coverage_31")),
    ]
}  # fmt: skip
"""Every model, in Table 1's row order (rows with ``table1=False`` are measured but not tabulated)."""

COMPARISON_ORDER = (("splatrl_31", "coverage_31"), ("splatrl_62", "splatrl_31"))
"""Comparisons listed first in the summary (the paper's claim, then the second iteration); the
others follow in :data:`MODELS` order."""


def table1_models() -> dict[str, Model]:
    """The models that are rows of Table 1, in order."""
    return {n: m for n, m in MODELS.items() if m.table1}


def gs_models() -> dict[str, Model]:
    """The models with a GS model (coarse and refined), in order."""
    return {n: m for n, m in MODELS.items() if m.kind != "floor"}


def comparisons() -> tuple[tuple[str, str], ...]:
    """The sweep's paired comparisons (A, B), A − B per seed: :data:`COMPARISON_ORDER` first."""
    pairs = [(m.name, b) for m in MODELS.values() for b in m.compare_with]
    first = [p for p in COMPARISON_ORDER if p in pairs]
    return tuple(first + [p for p in pairs if p not in first])


def reference_comparisons() -> tuple[tuple[str, str], ...]:
    """Comparisons (A, reference) with the upper references."""
    return tuple((a, m.name) for m in MODELS.values() for a in m.reference_for)


def capture_roles(model: Model) -> dict[str, str]:
    """``captures_<i>`` -> capture-source job of a refined model's refine job."""
    return {f"captures_{i}": job for i, job in enumerate(model.captures, start=1)}


def rollout_roles() -> tuple[str, ...]:
    """Capture sources whose images and counts the ``table1`` and ``figures`` stages read (those
    of Table 1's rows and of the capture-set comparison)."""
    used = {c for m in table1_models().values() for c in m.captures}
    return tuple(j for j, s in CAPTURE_SOURCES.items() if j in used or s.compared)


def controls() -> tuple[str, ...]:
    """Capture sources that are controls: compared, but not drawn as trajectories (no dynamics)."""
    return tuple(j for j, s in CAPTURE_SOURCES.items() if s.figure is None and s.compared)


def is_control_model(m: Model) -> bool:
    """A refined model whose every capture set is a control (e.g. random-31)."""
    return bool(m.captures) and set(m.captures) <= set(controls())


def figure_roles() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(required, optional) input roles of the ``figures`` stage: every PSNR grid on the lattice
    and every drawn trajectory, plus the dataset; the controls and their models' grids are
    optional (the figures then show the policies only)."""
    grids = [(f"psnr_grid_{n}", is_control_model(m)) for n, m in MODELS.items() if m.psnr_grid]
    trajectories = [j for j, s in CAPTURE_SOURCES.items() if s.figure]
    required = tuple(r for r, ctrl in grids if not ctrl) + tuple(trajectories) + ("dataset",)
    optional = tuple(r for r, ctrl in grids if ctrl) + controls()
    return required, optional


def table1_roles() -> tuple[str, ...]:
    """Input roles of the ``table1`` stage: each row's metrics, the GS models of Fig. 8, the target,
    the dataset and the capture folders (:func:`rollout_roles`)."""
    return (*(f"metrics_{n}" for n in table1_models()), *(f"gs_{n}" for n, m in MODELS.items() if m.fig8),
            "target", "dataset", *rollout_roles())  # fmt: skip
