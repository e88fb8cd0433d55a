# The rules of the stages, generated from workflow/stages.yaml (one row per stage of the registry):
# per stage `<stage>_job`, which runs one job (`splatrl <stage> --job ...`) into
# results/<stage>/<key>/, and the target `<stage>`: the job named after the stage where the plan has
# one (`psnr_grid`: the coarse model's grid), else every job of the stage (`refine`, `rollout`, ...),
# the same choice as `splatrl <stage>`.


def _stage_target(stage):
    def paths(wildcards):
        if stage in JOBS:
            return [path_of(stage)]
        found = paths_of_stage(stage)
        if not found:
            raise ValueError(f"target '{stage}': this configuration plans no job of stage {stage} (see `splatrl plan`)")
        return found

    return paths


for _stage, _row in STAGE_TABLE.items():
    _out = directory(f"results/{_stage}/{{key}}")
    if _row.get("report"):
        _out = report(
            _out,
            patterns=_row["report"].get("patterns", ["{name,[^/]+}.png"]),
            caption=f"../report/{_stage}.rst",
            category=_row["report"]["category"],
        )

    rule:
        name:
            f"{_stage}_job"
        input:
            unpack(job_inputs(_stage)),
        output:
            _out,
        params:
            job=job_spec(_stage),
            stage=_stage,  # the shell command is formatted when the job runs: a loop variable would be the last stage
            kernel_threads=kernel_threads(_row),
        log:
            stage_log(_stage),
        benchmark:
            stage_benchmark(_stage)
        threads: JOB_THREADS if _row["threads"] == "cores" else int(_row["threads"])
        resources:
            mem_mb=_row["local"]["mem_mb"],
            runtime=_row["local"]["runtime"],
        priority: job_priority(_stage)
        shell:
            "splatrl {params.stage} --job {params.job:q} --threads {params.kernel_threads} > {log} 2>&1"

    rule:
        name:
            _stage
        input:
            _stage_target(_stage),
