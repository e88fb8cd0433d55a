# Seed sweep: the experiment once per seed of `sweep.seeds` (splatrl.pipeline.plan adds them, each
# seed's Table 1 is the job `table1_seed<s>`), its statistics (stage sweep_summary) and
# results/sweep/, the published copy of the summary tables and figure.
#   snakemake --cores 2 sweep --configfile config/sweep.yaml    # Table 1's experiment, 10 seeds
#   snakemake --cores 2 sweep --configfile config/quick.yaml    # a quick look at reduced scale, 5 seeds


localrules:
    sweep,
    sensitivity,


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
    priority: job_priority("sweep_summary")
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


# Sensitivity study: per setting of `sensitivity.settings` its mechanism number (geometry only) and,
# for the settings of `sensitivity.run`, the experiment at each of `sensitivity.seeds`; the study
# (stage sensitivity_summary) and results/sensitivity/, its published copy.
#   snakemake --cores 2 sensitivity --configfile config/quick.yaml config/sensitivity.yaml


rule mechanism_job:
    input:
        unpack(job_inputs("mechanism")),
    output:
        directory("results/mechanism/{key}"),
    params:
        job=job_spec("mechanism"),
    log:
        stage_log("mechanism"),
    benchmark:
        stage_benchmark("mechanism")
    threads: JOB_THREADS
    resources:
        mem_mb=2000,
        runtime=20,
    priority: job_priority("mechanism")
    shell:
        "splatrl mechanism --job {params.job:q} --threads {threads} > {log} 2>&1"


rule sensitivity_summary_job:
    input:
        unpack(job_inputs("sensitivity_summary")),
    output:
        report(
            directory("results/sensitivity_summary/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/sensitivity_summary.rst",
            category="Sensitivity study",
        ),
    params:
        job=job_spec("sensitivity_summary"),
    log:
        stage_log("sensitivity_summary"),
    benchmark:
        stage_benchmark("sensitivity_summary")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=15,
    priority: job_priority("sensitivity_summary")
    shell:
        "splatrl sensitivity_summary --job {params.job:q} --threads {threads} > {log} 2>&1"


def _sensitivity_summary_folder(wildcards):
    if "sensitivity_summary" not in JOBS:
        raise ValueError(
            "target 'sensitivity' needs sensitivity.settings: "
            "snakemake --cores 2 sensitivity --configfile config/quick.yaml config/sensitivity.yaml"
        )
    return path_of("sensitivity_summary")


rule sensitivity:
    input:
        summary=_sensitivity_summary_folder,
    output:
        directory("results/sensitivity"),
    log:
        "results/logs/sensitivity.log",
    shell:
        "splatrl publish {input.summary} --to {output} > {log} 2>&1"


# Completion study: the chain to the second Splat-RL rollout per seed of `completion.seeds` and per
# float-level perturbation of `completion.perturb_ulp`; its table (stage completion_summary) and
# results/completion/, the published copy.
#   snakemake --cores 2 completion --configfile config/completion.yaml


localrules:
    completion,


rule completion_summary_job:
    input:
        unpack(job_inputs("completion_summary")),
    output:
        directory("results/completion_summary/{key}"),
    params:
        job=job_spec("completion_summary"),
    log:
        stage_log("completion_summary"),
    benchmark:
        stage_benchmark("completion_summary")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    priority: job_priority("completion_summary")
    shell:
        "splatrl completion_summary --job {params.job:q} --threads {threads} > {log} 2>&1"


def _completion_summary_folder(wildcards):
    if "completion_summary" not in JOBS:
        raise ValueError(
            "target 'completion' needs completion.seeds: snakemake --cores 2 completion --configfile config/completion.yaml"
        )
    return path_of("completion_summary")


rule completion:
    input:
        summary=_completion_summary_folder,
    output:
        directory("results/completion"),
    log:
        "results/logs/completion.log",
    shell:
        "splatrl publish {input.summary} --to {output} > {log} 2>&1"
