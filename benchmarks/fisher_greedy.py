"""FisherRF's greedy control (``control_fisher_greedy``): CPU seconds of its selection on a finished
run's folders, with the lattice cameras kept between evaluations (``CAMERA_CACHE_BYTES``, the
default) against a cache of one camera (what the control did before), and whether both pick the
same views with the same gains as the run's own control stage.

    python benchmarks/fisher_greedy.py [--results results] [--picks 31]

``--results``: a results/ folder holding a finished ``control_fisher_greedy`` job (the default
run's); ``--picks`` below the budget times the first picks only (the early picks re-evaluate the
most pairs). Each selection runs once (it takes minutes); the torch ops on one thread, as in the
stage.
"""

import argparse
import json
import time
from pathlib import Path

import splatrl  # noqa: F401  (before numpy/torch: the pinned numeric recipe, splatrl.core.numerics)
import torch

from splatrl.rl import controls


def _control_folder(results: Path) -> Path:
    for f in sorted((results / "control").iterdir()):
        stage = f / "stage.json"
        if stage.is_file() and json.loads(stage.read_text())["cfg"].get("variant", {}).get("kind") == "fisher_greedy":
            return f
    raise SystemExit(f"fisher_greedy benchmark: no finished control_fisher_greedy job under {results / 'control'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--picks", type=int, default=31)
    a = ap.parse_args()
    folder = _control_folder(a.results)
    stage = json.loads((folder / "stage.json").read_text())
    inputs, novelty = stage["inputs"], float(stage["cfg"]["env"]["novelty_deg"])
    want = json.loads((folder / "metrics.json").read_text())["eig_gain"][: a.picks]
    torch.set_num_threads(1)
    default = controls.CAMERA_CACHE_BYTES
    for label, budget in (("one camera", 0), ("camera cache", default)):
        controls.CAMERA_CACHE_BYTES = budget
        greedy = controls.FisherGreedy(a.results / inputs["fisher_grid"], a.results / inputs["gs"],
                                       a.results / inputs["dataset"])  # fmt: skip
        calls = [0]
        inner = greedy.vf.diagonal

        def counted(*args, **kwargs):
            calls[0] += 1
            return inner(*args, **kwargs)

        greedy.vf.diagonal = counted
        w0, c0 = time.perf_counter(), time.process_time()
        got = greedy.select(a.picks, novelty)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        same = [float(g) for g in got["eig_gain"]] == want
        print(f"{label:12s} {a.picks} picks: {cpu:7.1f} CPU-s ({wall:.1f} s wall), {calls[0]} Fisher diagonals, "
              f"{len(greedy._cam)} cameras held ({greedy._cam_bytes / 1e9:.2f} GB); "
              f"the control stage's gains: {'same' if same else 'DIFFERENT'}")  # fmt: skip
    controls.CAMERA_CACHE_BYTES = default


if __name__ == "__main__":
    main()
