"""Stage ``fisher_grid``: FisherRF's expected information gain (Jiang, Lei and Daniilidis, ECCV
2024) of a GS model on the PSNR grid's lattice (Sun contexts × view directions), the reward of
``splatrl-fisher`` and the scores of ``fisher-greedy`` (:mod:`splatrl.reward.fisher`: the
definitions, the prior λ and the reward map).

Inputs: ``gs`` (the model, ``model.pt``), ``dataset`` (``meta.json``: Sun contexts, range, image
size; the ``train`` split: H_train), ``lattice_gt`` (the lattice every grid on it shares: its views
and size are checked, its images are not read). Outputs: ``fisher_grid.csv``
(:data:`splatrl.reward.fisher.FISHER_COLUMNS`), ``grid_meta.json`` (as the PSNR grid's, plus the
``fisher_grid`` settings), ``fisher_h_train.pt`` (H_train per parameter, for the greedy selection),
``metrics.json`` (pairs, EIG and reward statistics, where the information lies) and ``timings.json``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from splatrl.core.io import write_json, write_timings
from splatrl.core.stagefiles import METRICS_FILE


def run(cfg: dict, inputs: dict[str, Path], out: Path) -> None:
    from splatrl.reward.fisher import fisher_grid

    for role in ("gs", "dataset", "lattice_gt"):
        if role not in inputs:
            raise KeyError(f"fisher_grid needs input {role!r}, got {sorted(inputs)}")
    t0 = time.perf_counter()
    table, info = fisher_grid(cfg, Path(inputs["gs"]), Path(inputs["dataset"]), Path(inputs["lattice_gt"]), Path(out),
                              progress=True)  # fmt: skip
    lit = table[~table["eclipse"].astype(bool)]
    g = lit["eig_db"].to_numpy(float)
    vf, H = info["view_fisher"], info["H_train"]
    keep = info["keep"]
    share = {name: float(H[:, s][:, keep[s]].sum()) for name, s in vf.layout.items()}
    total = sum(share.values()) or 1.0
    write_json(Path(out) / METRICS_FILE, {
        "n_pairs": int(info["n_pairs"]),
        "n_gaussians": int(vf.N),
        "n_parameters": int(vf.P),
        "n_parameters_kept": int(keep.sum()),
        "eig_db_quantiles": {q: float(np.quantile(g, float(q))) for q in ("0.05", "0.25", "0.5", "0.75", "0.95")},
        "mean_reward": float(lit["reward"].mean()),
        "reward_one_share": float((lit["reward"] >= 1.0).mean()),
        "reward_zero_share": float((lit["reward"] <= 0.0).mean()),
        "h_train_share": {k: v / total for k, v in share.items()},  # where the training views' information lies
    })  # fmt: skip
    write_timings(Path(out), {"h_train_s": info["h_train_s"], "grid_s": info["grid_s"],
                              "ms_per_pair": 1e3 * info["grid_s"] / max(int(info["n_pairs"]), 1),
                              "total_s": time.perf_counter() - t0})  # fmt: skip
