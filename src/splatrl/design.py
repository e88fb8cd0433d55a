"""The experiment's design in one place: the capture sets and how each is made, the models built
from them, and the comparisons between models.

The job plan (:mod:`splatrl.pipeline.plan`) is a loop over these tables: per capture source its
jobs (a policy: the PSNR grid and reward model it learns on, its training and its rollout; a
control: its selection), per model its refinement, mesh, metrics and optional PSNR grid. Table 1's
rows and labels (:mod:`splatrl.recon.table`), the inputs of the ``table1`` and ``figures`` stages,
the figures' trajectories and labels, the capture-set comparison and the sweep's paired
comparisons (:mod:`splatrl.stats.seeds`) read them too. Adding a model is a row of :data:`MODELS`;
adding a policy is a row of :data:`CAPTURE_SOURCES` (plus, for a new reward field, a row of
:data:`REWARD_FIELDS` and the code that reads its grid). ``tests/test_design.py`` adds a dummy
model and a dummy policy to a copy of the package and checks that every consumer follows.
What the tables do not list: the coarse chain (target, dataset, coarse model, the lattice's ground
truth) and the studies over configs (seed sweep, sensitivity, completion), which repeat the whole
experiment.

Labels may hold ``{images}``: the consumer fills in the images the model was refined on (the
configured budget per capture set), so a config with another budget labels its rows truly.

This module imports nothing from the package: every layer may read it.
"""

from __future__ import annotations

from dataclasses import dataclass

COARSE = "coarse"
"""The coarse model's name in :data:`MODELS`: the model every first-iteration source plans with."""


@dataclass(frozen=True)
class RewardField:
    """A field a ``reward_model`` job can fit: a grid over (Sun context, view direction) of some
    model, written by a grid stage (:mod:`splatrl.stages.reward_model` maps the field to the file
    and columns it reads)."""

    name: str
    """The ``reward_model`` variant's field (``psnr``: the paper's eq. 10 reward)."""
    suffix: str = ""
    """Job-name suffix of its reward model and policy (``reward_model_geo``); empty for ``psnr``."""
    stage: str = "psnr_grid"
    """The stage whose folder holds the grid (an input role of ``reward_model`` of that name)."""


REWARD_FIELDS: dict[str, RewardField] = {
    f.name: f for f in [RewardField("psnr"), RewardField("geometry", suffix="geo"),
                        RewardField("fisher", suffix="fisher", stage="fisher_grid")]
}
"""Every reward field a policy may learn on."""


@dataclass(frozen=True)
class Policy:
    """How a policy's capture set is made: a ``train_policy`` job on its objective, then a
    ``rollout`` job of the trained policy."""

    kind: str
    """``splatrl`` (learns on a reward model fit to :attr:`reward` of :attr:`model`'s grid) or
    ``coverage`` (the waypoint heuristic of the coarse views)."""
    reward: str = "psnr"
    """The reward field (:data:`REWARD_FIELDS`) of a ``splatrl`` policy."""
    model: str = COARSE
    """The model (:data:`MODELS`) whose grid the reward model fits and that the rollout plans with
    (its pre-capture PSNR): the coarse model, or a refined one for a later iteration."""
    iteration: int = 1
    """1, or one more than the iteration of the source it :attr:`continues`."""
    continues: str | None = None
    """The capture source (a policy) whose rollout this one continues: from where it ended, with its
    views in the novelty buffer (config ``iteration2``: warm start, start, prior views)."""


@dataclass(frozen=True)
class Control:
    """How a control's capture set is made: a ``control`` job, no policy and no dynamics."""

    rule: str
    """Selection rule (:data:`splatrl.core.variants.CONTROL_RULES`): ``random``, ``oracle`` or
    ``fisher_greedy``."""
    grid: str | None = None
    """The grid stage of :attr:`model` whose folder the rule reads (input role of that name):
    ``psnr_grid`` (the oracle's measured reward), ``fisher_grid`` (fisher-greedy's information
    gain), or None (random)."""
    model: str = COARSE
    """The model whose pre-capture PSNR the captures record (and whose grid the rule may read)."""


@dataclass(frozen=True)
class Trajectory:
    """How the figures draw a capture set: a series of Fig. 6, and for a policy its own figure."""

    key: str
    """Its key in the figures' code and in ``figures.json``'s ``policies``."""
    curve: str
    """Its series label in Fig. 6 (illumination)."""
    stem: str | None = None
    """File stem of its own figure (Figs. 3-5), None: Fig. 6 only. A policy that continues another
    is drawn with it (both trajectories)."""
    title: str = ""
    """That figure's title, before `` (<n> captures)``."""
    color: str | None = None
    """Its colour in Fig. 6; None: the trajectory colour of its iteration (``plots.paper.TRAJ_COLORS``)."""
    linestyle: str = "-"
    map_title: str | None = None
    """For a continuing policy: the title of its model's PSNR-map panel (its reward)."""


@dataclass(frozen=True)
class CaptureSource:
    """A set of captured images: a policy's rollout or a control's selection (a planned job)."""

    job: str
    """Job name in the plan: ``rollout_<name>`` for a policy (its training job is
    ``train_policy_<name>``), ``control_<name>`` for a control."""
    label: str
    """Name in the capture-set comparison (``capture_sets.csv``)."""
    make: Policy | Control
    """How it is made."""
    drawn: Trajectory | None = None
    """How the figures draw it (Figs. 3-6), or None (not drawn)."""
    compared: bool = True
    """Whether the ``table1`` stage's capture-set comparison includes it."""

    @property
    def name(self) -> str:
        """The job name without its stage (``splatrl_1``, ``random``)."""
        return self.job.split("_", 1)[1]

    @property
    def is_policy(self) -> bool:
        return isinstance(self.make, Policy)


CAPTURE_SOURCES: dict[str, CaptureSource] = {
    s.job: s
    for s in [
        CaptureSource("rollout_coverage", "coverage", Policy("coverage"),
                      Trajectory("coverage", "coverage", "fig3_coverage", "Coverage policy", color="tab:blue")),
        CaptureSource("rollout_splatrl_1", "splatrl-1", Policy("splatrl"),
                      Trajectory("splatrl_1", "Splat-RL, trajectory 1", "fig4_splatrl_1", "Splat-RL, one trajectory")),
        CaptureSource("rollout_splatrl_2", "splatrl-2",
                      Policy("splatrl", model="splatrl_31", iteration=2, continues="rollout_splatrl_1"),
                      Trajectory("splatrl_2", "Splat-RL, trajectory 2", "fig5_splatrl_2", "Splat-RL, two trajectories",
                                 map_title="the Splat-RL-31 model's PSNR map\n(the second trajectory's reward)")),
        CaptureSource("rollout_splatrl_geo", "splatrl-geo", Policy("splatrl", reward="geometry"),
                      Trajectory("splatrl_geo", "Splat-RL, geometric reward", "fig4b_splatrl_geo",
                                 "Splat-RL, geometric reward", color="tab:green")),
        CaptureSource("rollout_splatrl_fisher", "splatrl-fisher", Policy("splatrl", reward="fisher"),
                      Trajectory("splatrl_fisher", "Splat-RL, information-gain reward", "fig4c_splatrl_fisher",
                                 "Splat-RL, information-gain reward", color="tab:purple")),
        CaptureSource("control_random", "random (control)", Control("random"),
                      Trajectory("random", "random (control, ignores dynamics)", color="0.45", linestyle="--")),
        CaptureSource("control_fisher_greedy", "fisher-greedy (reference)", Control("fisher_greedy", grid="fisher_grid"),
                      Trajectory("fisher_greedy", "FisherRF greedy (reference, ignores dynamics)", color="tab:brown",
                                 linestyle=":")),
        CaptureSource("control_oracle", "oracle (reference)", Control("oracle", grid="psnr_grid"), compared=False),
    ]
}  # fmt: skip
"""Every capture set of the experiment, by job name, in the capture-set comparison's order.
Geometry-aware Splat-RL and information-gain Splat-RL (beyond the paper) are the same PPO,
dynamics, start, budget and seed on the reward map of the coarse model's geometric error grid
(:mod:`splatrl.reward.geo`) and of its FisherRF information-gain grid (:mod:`splatrl.reward.fisher`);
fisher-greedy is FisherRF's own selection on that grid (the largest EIG, its information added,
repeated), and oracle-31 the 31 best lit, mutually novel views by the coarse model's measured
reward: both upper references that ignore the dynamics."""


@dataclass(frozen=True)
class Model:
    """A model of the comparison: a GS model refined from the coarse set plus capture sets (or the
    coarse model itself, or the ground-truth floor), with how it is reported."""

    name: str
    """Row key and job-name suffix (``refine_<name>``, ``mesh_<name>``, ``metrics_<name>``)."""
    label: str
    """Its row label in Table 1 (``{images}``: its images, see the module's docstring)."""
    short: str | None = None
    """Its label in the figures (Fig. 7) and the PSNR-change tables; None: not in them."""
    captures: tuple[str, ...] = ()
    """Capture sources (:data:`CAPTURE_SOURCES` job names) refined on top of the coarse set, in
    order (``captures_1``, ``captures_2``, ...: any number); empty for the coarse model and the floor."""
    kind: str = "refined"
    """``refined`` (a refine job), ``coarse`` (the coarse GS model) or ``floor`` (the ground-truth
    mesh: no GS model)."""
    table1: bool = True
    """A row of Table 1 (False: measured like the others, compared in the sweep, not tabulated)."""
    psnr_grid: bool = False
    """Whether the model gets a PSNR grid on the reward lattice (the PSNR-change figure, Fig. 7)."""
    panel: str | None = None
    """Its label in Fig. 7's per-context panels; None: :attr:`short`."""
    fig8: str | None = None
    """Its panel title in Fig. 8 (depth maps around the withheld panel); None: not drawn."""
    paper: tuple[str, float, float, float] | None = None
    """The paper's Table 1 row: (label, Chamfer, HD95, HD), each ÷ the solar-panel span."""
    paper_rank: int | None = None
    """Its place in the paper's ordering (1: lowest distances), which Table 1 checks; None: not in it."""
    paper_name: tuple[str, str] | None = None
    """Its names in the ordering's sentence: in the ordering, and in the list of failing values
    (``("heuristic coverage", "coverage")``, ``Splat-RL {images}`` twice)."""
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
        Model("coverage_31", "Heuristic coverage ({images})", "coverage, {images} images", ("rollout_coverage",),
              psnr_grid=True, fig8="Coverage ({images})", paper=("Heuristic coverage", 0.0704, 0.1696, 0.3008),
              paper_rank=3, paper_name=("heuristic coverage", "coverage"), compare_with=("random_31",)),
        Model("random_31", "Random control ({images})", "random, {images} images (control)", ("control_random",),
              psnr_grid=True),
        Model("splatrl_31", "Splat-RL one trajectory ({images})", "Splat-RL, {images} images", ("rollout_splatrl_1",),
              psnr_grid=True, fig8="Splat-RL ({images})", paper=("Splat-RL one trajectory", 0.0394, 0.0789, 0.2073),
              paper_rank=2, paper_name=("Splat-RL {images}",) * 2, compare_with=("coverage_31", "random_31")),
        Model("splatrl_62", "Splat-RL two trajectories ({images})", "Splat-RL, {images} images (2 trajectories)",
              ("rollout_splatrl_1", "rollout_splatrl_2"), psnr_grid=True, panel="Splat-RL, {images} images",
              fig8="Splat-RL ({images})", paper=("Splat-RL two trajectories", 0.0217, 0.0302, 0.1075), paper_rank=1,
              paper_name=("Splat-RL {images}",) * 2, compare_with=("splatrl_31", "random_31")),
        Model("splatrl_geo_31", "Splat-RL geometric reward ({images})", "Splat-RL geometric, {images} images",
              ("rollout_splatrl_geo",), fig8="Splat-RL geo ({images})", compare_with=("coverage_31", "splatrl_31")),
        Model("splatrl_fisher_31", "Splat-RL information gain ({images})", "Splat-RL info-gain, {images} images",
              ("rollout_splatrl_fisher",), fig8="Splat-RL EIG ({images})", compare_with=("splatrl_31", "coverage_31")),
        Model("fisher_greedy_31", "FisherRF greedy reference ({images}, no dynamics)",
              "FisherRF greedy, {images} images (reference)", ("control_fisher_greedy",)),
        Model("gt_floor", "Ground-truth depth floor", kind="floor"),
        Model("oracle_31", "Oracle reference ({images})", captures=("control_oracle",), table1=False,
              reference_for=("splatrl_31", "coverage_31", "fisher_greedy_31")),
    ]
}  # fmt: skip
"""Every model, in Table 1's row order (rows with ``table1=False`` are measured but not tabulated)."""

@dataclass(frozen=True)
class Metric:
    """A column of Table 1 the sweep compares models on."""

    name: str
    """Its ``table1.csv`` column (and the metrics stage's ``metrics.json`` key, unless measured from
    the capture sets: ``delta_v_mps``)."""
    lower_is_better: bool
    label: str
    """Its label in the sweep's tables and plots."""
    header: str
    """Its header in ``table1.md``."""
    digits: int
    """Decimals in ``table1.md``."""
    measured: bool = True
    """From the metrics stage's ``metrics.json`` (False: from the capture sets, ``delta_v_mps``)."""


METRICS: dict[str, Metric] = {
    m.name: m
    for m in [
        Metric("chamfer", True, "Chamfer / D", "Chamfer", 4),  # Chamfer distance ÷ D
        Metric("hd95", True, "HD95 / D", "HD95", 4),  # 95th-percentile Hausdorff distance ÷ D
        Metric("hd", True, "HD / D", "HD", 4),  # Hausdorff distance ÷ D
        Metric("wing_chamfer", True, "wing Chamfer / D", "Wing Chamfer", 4),  # on the withheld wing ÷ D
        Metric("wing_completeness", False, "wing completeness", "Wing compl.", 3),  # withheld-wing points within the threshold
        Metric("fscore", False, "F-score", "F-score", 3),  # F-score at the metrics threshold
        Metric("psnr_in_cone", False, "PSNR in cone [dB]", "PSNR in [dB]", 2),  # held-out PSNR inside the withheld cone
        Metric("psnr_out_cone", False, "PSNR out of cone [dB]", "PSNR out [dB]", 2),  # and outside it
        Metric("delta_v_mps", True, "ΔV [m/s]", "ΔV [m/s]", 3, measured=False),  # ΔV used for the captures
    ]
}  # fmt: skip
"""Every metric of Table 1 and the sweep, in column order (the config's ``sweep.primary_metric``
is one of them)."""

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
    """Capture sources that are controls and compared (drawn, if at all, in Fig. 6 only)."""
    return tuple(j for j, s in CAPTURE_SOURCES.items() if not s.is_policy and s.compared)


def is_control_model(m: Model) -> bool:
    """A refined model whose every capture set is a control (e.g. random-31)."""
    return bool(m.captures) and set(m.captures) <= set(controls())


def trajectories() -> dict[str, CaptureSource]:
    """Capture sources the figures draw, by job name (the policies required, the controls optional)."""
    return {j: s for j, s in CAPTURE_SOURCES.items() if s.drawn is not None}


def chain(job: str) -> tuple[str, ...]:
    """The capture sources a policy's rollout continues, first to ``job`` itself."""
    out = [job]
    while isinstance(CAPTURE_SOURCES[out[0]].make, Policy) and CAPTURE_SOURCES[out[0]].make.continues:
        out.insert(0, CAPTURE_SOURCES[out[0]].make.continues)
    return tuple(out)


def paper_ordering() -> tuple[str, ...]:
    """The models of the paper's ordering, best (lowest distances) first (:attr:`Model.paper_rank`)."""
    ranked = [m for m in MODELS.values() if m.paper_rank is not None]
    return tuple(m.name for m in sorted(ranked, key=lambda m: m.paper_rank))


def images_label(label: str | None, images: int | None) -> str | None:
    """``label`` with ``{images}`` filled in (the images the model was refined on)."""
    if label is None or "{images}" not in label:
        return label
    return label.replace("{images}", "?" if images is None else str(int(images)))


def model_images(m: Model, budget: int) -> int:
    """The images a model is refined on at ``budget`` images per capture set."""
    return budget * len(m.captures)


def figure_roles() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(required, optional) input roles of the ``figures`` stage: every PSNR grid on the lattice
    and every drawn trajectory, plus the dataset; the controls and their models' grids are
    optional (the figures then show the policies only)."""
    grids = [(f"psnr_grid_{n}", is_control_model(m)) for n, m in MODELS.items() if m.psnr_grid]
    drawn = [j for j, s in trajectories().items() if s.is_policy]
    required = tuple(r for r, ctrl in grids if not ctrl) + tuple(drawn) + ("dataset",)
    optional = tuple(r for r, ctrl in grids if ctrl) + controls()
    return required, optional


def table1_roles() -> tuple[str, ...]:
    """Input roles of the ``table1`` stage: each row's metrics, the GS models of Fig. 8, the target,
    the dataset and the capture folders (:func:`rollout_roles`)."""
    return (*(f"metrics_{n}" for n in table1_models()), *(f"gs_{n}" for n, m in MODELS.items() if m.fig8),
            "target", "dataset", *rollout_roles())  # fmt: skip
