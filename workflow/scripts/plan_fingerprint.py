"""The plan of a config with the source digests held fixed, to show that a refactor plans the same
jobs: every job name -> its stage and key, and per job its stage, config slice and inputs, where a
key is computed as usual except that every module's source digest is one constant (any source edit
changes every real key; this fingerprint changes only with what a job reads and its inputs).

    python workflow/scripts/plan_fingerprint.py before.json [overlay.yaml ...]   # at the old commit
    python workflow/scripts/plan_fingerprint.py after.json [overlay.yaml ...]    # at the new one
    python workflow/scripts/plan_fingerprint.py --compare before.json after.json

Run from a checkout's root with its ``src`` on PYTHONPATH (``PYTHONPATH=<tree>/src``).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path


def fingerprint(overlays: list[str]) -> dict:
    import splatrl.pipeline.keys as keys

    def job_key(stage, cfg_slice, inputs):  # the key of splatrl.pipeline.keys without the source digest
        doc = {"stage": stage.name, "cfg": cfg_slice, "inputs": {r: j.key for r, j in sorted(inputs.items())},
               "source": "FIXED"}  # fmt: skip
        return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str).encode()).hexdigest()[
            : keys.KEY_LENGTH]  # fmt: skip

    keys.job_key = job_key
    from splatrl.pipeline import load_config, plan

    jobs = plan(load_config([Path("config/config.yaml"), *map(Path, overlays)], {}))
    every = {f"{j.stage}/{j.key}": {"stage": j.stage, "cfg": j.cfg,
                                     "inputs": {r: f"{i.stage}/{i.key}" for r, i in sorted(j.inputs.items())}}
             for j in keys.all_jobs(jobs).values()}  # fmt: skip
    return {"names": {n: f"{j.stage}/{j.key}" for n, j in jobs.items()}, "jobs": dict(sorted(every.items()))}


def compare(a: dict, b: dict) -> list[str]:
    """What differs between two fingerprints (empty: the same jobs, names, stages, inputs and keys)."""
    out = [f"{n}: {a['names'].get(n)} -> {b['names'].get(n)}" for n in sorted(set(a["names"]) | set(b["names"]))
           if a["names"].get(n) != b["names"].get(n)]  # fmt: skip
    out += [f"job {k}: only in one plan or different" for k in sorted(set(a["jobs"]) | set(b["jobs"]))
            if a["jobs"].get(k) != b["jobs"].get(k)]  # fmt: skip
    return out


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        diff = compare(*(json.loads(Path(p).read_text()) for p in sys.argv[2:4]))
        print("\n".join(diff) or "identical: the same jobs, names, stages, config slices, inputs and keys")
        sys.exit(1 if diff else 0)
    Path(sys.argv[1]).write_text(json.dumps(fingerprint(sys.argv[2:]), indent=1, default=str))
