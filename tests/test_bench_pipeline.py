"""benchmarks/pipeline.py: a job's CPU time is the larger of Snakemake's sampled figure and the
stage's own."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_pipeline", ROOT / "benchmarks" / "pipeline.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _benchmark(results: Path, stage: str, key: str, wall: float, cpu) -> None:
    path = results / "benchmarks" / stage / f"{key}.tsv"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("s\th:m:s\tmax_rss\tcpu_time\n" f"{wall}\t0:00:{int(wall):02d}\t100.0\t{cpu}\n")


def test_job_cpu_is_the_larger_of_the_two_figures(tmp_path, base_config, bench):
    from splatrl.pipeline import plan

    jobs = plan(base_config)
    results = tmp_path / "results"
    target, dataset, coarse = jobs["target"], jobs["dataset"], jobs["coarse_gs"]
    _benchmark(results, "target", target.key, 10.0, 3.0)  # psutil lost the job's last interval
    target.path(results).mkdir(parents=True)
    (target.path(results) / "timings.json").write_text(json.dumps({"stage_wall_s": 9.5, "stage_cpu_s": 8.0}))
    _benchmark(results, "dataset", dataset.key, 20.0, 15.0)  # an older runner: no stage_cpu_s
    dataset.path(results).mkdir(parents=True)
    (dataset.path(results) / "timings.json").write_text(json.dumps({"stage_wall_s": 19.0}))
    _benchmark(results, "coarse_gs", coarse.key, 30.0, "-")  # no psutil figure, no folder
    df = bench.collect(base_config, results).set_index("stage")
    assert df.loc["target", "cpu_s"] == 8.0
    assert df.loc["dataset", "cpu_s"] == 15.0
    assert df.loc["coarse_gs", "cpu_s"] != df.loc["coarse_gs", "cpu_s"]  # NaN: unknown, not zero
    assert df.loc["coarse_gs", "wall_s"] == 30.0
