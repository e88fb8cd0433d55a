# Seed sweep: the experiment once per seed of `sweep.seeds` (splatrl.pipeline.plan adds them, each
# seed's Table 1 is the job `table1_seed<s>`), its statistics (stage sweep_summary) and
# results/sweep/, the published copy of the summary tables and figure.
#   snakemake --cores 2 sweep --configfile config/sweep.yaml


localrules:
    sweep,


rule sweep_summary_job:
    input:
        unpack(job_inputs("sweep_summary")),
    output:
        report(
            directory("results/sweep_summary/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/sweep_summary.rst",
            category="Seed sweep",
        ),
    params:
        job=job_spec("sweep_summary"),
    log:
        stage_log("sweep_summary"),
    benchmark:
        stage_benchmark("sweep_summary")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=15,
    shell:
        "splatrl sweep_summary --job {params.job:q} --threads {threads} > {log} 2>&1"


def _sweep_summary_folder(wildcards):
    if "sweep_summary" not in JOBS:
        raise ValueError(
            "target 'sweep' needs sweep.seeds to list at least 2 seeds: "
            "snakemake --cores 2 sweep --configfile config/sweep.yaml"
        )
    return path_of("sweep_summary")


rule sweep:
    input:
        summary=_sweep_summary_folder,
    output:
        directory("results/sweep"),
    log:
        "results/logs/sweep.log",
    shell:
        "splatrl publish {input.summary} --to {output} > {log} 2>&1"
