"""Stage ``control``: capture sets without a policy and without dynamics, of two kinds.

* ``random`` (``random-31``, a control): 31 view directions uniform over the full sphere and true
  anomalies uniform over the lit part of the orbit (seeded by the config's ``seed``), kept only
  when at least ``env.novelty_deg`` from every earlier one, as a policy's successful captures are.
  It answers whether either policy beats 31 arbitrary extra images.
* ``fisher_greedy`` (``fisher-greedy-31``, an upper reference): FisherRF's greedy selection on the
  coarse model's information-gain grid (largest EIG, its Fisher information added, repeated; the
  novelty rule and candidates of the oracle), input ``fisher_grid`` (that stage's folder).
* ``oracle`` (``oracle-31``, an upper reference): the 31 (Sun context, view direction) pairs of
  the coarse model's measured PSNR grid with the highest reward (eq. 10), taken greedily, each
  view at least ``env.novelty_deg`` from the views already taken; Sun direction and true anomaly
  are those of the pair's context. It is what a planner with the measured error map and free
  motion could take: no dynamics, no policy, lit contexts only (eclipse rows have reward 0).

Every output labels the set (``kind``), with no trajectory and zero ΔV. Inputs: ``gs``
(pre-capture PSNR), ``target``, ``dataset``, and for ``oracle`` ``psnr_grid`` (the coarse model's
``psnr_grid`` stage folder). Outputs: the capture set (:mod:`splatrl.rl.captures`) and ``metrics.json``.
The selection algorithms are :mod:`splatrl.rl.controls`.
"""

from __future__ import annotations

from pathlib import Path


from splatrl.core.io import write_json
from splatrl.core.stagefiles import METRICS_FILE
from splatrl.core.variants import ControlVariant
from splatrl.env.config import EnvConfig
from splatrl.orbit.config import OrbitConfig
from splatrl.rl.captures import capture_set_summary, write_capture_set
from splatrl.rl.controls import LABELS, FisherGreedy, control_captures, read_grid_for_oracle


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    from splatrl.gs.model import MODEL_FILE, GaussianModel
    from splatrl.target import load_target

    kind = ControlVariant.from_cfg(cfg).kind
    ecfg = EnvConfig.from_dict(cfg["env"])
    seed = int(cfg["seed"])
    orbit, grid, greedy = None, None, None
    if kind == "random":
        orbit = OrbitConfig.from_dict(cfg["orbit"])
    else:
        role = "psnr_grid" if kind == "oracle" else "fisher_grid"
        if role not in inputs:
            raise KeyError(f"control ({kind}) needs input {role!r} (the coarse model's {role} folder), got {sorted(inputs)}")
        if kind == "oracle":
            grid = read_grid_for_oracle(inputs[role])
        else:
            greedy = FisherGreedy(inputs[role], inputs["gs"], inputs["dataset"])
    caps, extra = control_captures(kind, ecfg.budget, ecfg.novelty_deg, seed, orbit=orbit, grid=grid, greedy=greedy)
    out = Path(out)
    gs = GaussianModel.load(Path(inputs["gs"]) / MODEL_FILE)
    table = write_capture_set(out, caps, load_target(inputs["target"]), cfg["render"], Path(inputs["dataset"]), gs)
    write_json(out / METRICS_FILE, {
        "kind": kind, "iteration": 1, "seed": seed, "label": LABELS[kind],
        "delta_v_used": 0.0, "delta_v_total": 0.0, "event": "", "budget": int(ecfg.budget), **extra,
        **capture_set_summary(table),
    })  # fmt: skip
