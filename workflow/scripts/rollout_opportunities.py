"""Per rollout folder of a results tree, the capture opportunities left after its last capture.

    python workflow/scripts/rollout_opportunities.py results [--short-only] > opportunities.csv

Each rollout's own ``stage.json`` gives its env and orbit config, seed and variant; the float
perturbation (``gs.init_perturb_ulp``) comes from the coarse model it descends from. A second
iteration's novelty also counts the first rollout's views. Columns: kind, iteration, seed,
perturb_ulp, captures, budget, event, then :func:`splatrl.rl.opportunities.capture_opportunities`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

from splatrl.core.stagefiles import METRICS_FILE, STAGE_FILE
from splatrl.env.inspection import make_inspection_env
from splatrl.rl.captures import CAPTURES_FILE
from splatrl.rl.opportunities import capture_opportunities
from splatrl.rl.train import previous_views
from splatrl.rl.rollouts import DECISIONS_FILE


def _stage(results: Path, ref: str) -> dict:
    return json.loads((results / ref / STAGE_FILE).read_text())


def perturb_ulp(results: Path, rollout: dict) -> int:
    """The ``gs.init_perturb_ulp`` of the coarse model a rollout descends from."""
    gs = _stage(results, rollout["inputs"]["gs"])
    if gs["stage"] != "coarse_gs":  # iteration 2 flies on a refined model: go through the first rollout
        return perturb_ulp(results, _stage(results, rollout["inputs"]["previous"]))
    return int(gs["cfg"]["gs"].get("init_perturb_ulp", 0))


def rows(results: Path, short_only: bool = False):
    for folder in sorted((results / "rollout").glob("[0-9a-f]*")):
        if not (folder / STAGE_FILE).is_file():
            continue
        st = json.loads((folder / STAGE_FILE).read_text())
        m = json.loads((folder / METRICS_FILE).read_text())
        if short_only and m["n_captures"] >= m["budget"]:
            continue
        cfg, variant = st["cfg"], st["cfg"].get("variant") or {}
        env = make_inspection_env(cfg, "splatrl" if variant.get("kind") == "splatrl" else "coverage")
        prior = previous_views(results / st["inputs"]["previous"]) if "previous" in st["inputs"] else None
        opp = capture_opportunities(env, pd.read_csv(folder / DECISIONS_FILE), pd.read_csv(folder / CAPTURES_FILE), prior)
        yield {"folder": folder.name, "kind": variant.get("kind"), "iteration": variant.get("iteration"),
               "reward": variant.get("reward", "psnr"), "seed": cfg.get("seed"), "perturb_ulp": perturb_ulp(results, st),
               "captures": m["n_captures"], "budget": m["budget"], "event": m["event"], **opp}  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--short-only", action="store_true", help="only rollouts short of their budget")
    args = ap.parse_args(argv)
    df = pd.DataFrame(list(rows(args.results, args.short_only)))
    df.to_csv(sys.stdout, index=False, float_format="%.4g")
    return 0


if __name__ == "__main__":
    sys.exit(main())
