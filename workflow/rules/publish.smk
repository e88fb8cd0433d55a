# The published copies: results/paper/ (Table 1 and every paper figure), and the studies' tables
# and figures: results/sweep/, results/sensitivity/, results/completion/. Each copies a summary
# stage's folder (`splatrl publish`); a study's target tells how to plan it when the config does not.


rule paper:
    input:
        table1=path_of("table1"),
        figures=path_of("figures"),
    output:
        directory("results/paper"),
    log:
        "results/logs/paper.log",
    shell:
        "splatrl publish {input.table1} {input.figures} --to {output} > {log} 2>&1"


# Seed sweep: the experiment once per seed of `sweep.seeds` (splatrl.pipeline.plan adds them, each
# seed's Table 1 is the job `table1_seed<s>`), its statistics (stage sweep_summary) and
# results/sweep/, the published copy of the summary tables and figure.
#   snakemake --cores 2 sweep --configfile config/sweep.yaml    # Table 1's experiment, 10 seeds
#   snakemake --cores 2 sweep --configfile config/quick.yaml    # a quick look at reduced scale, 5 seeds


localrules:
    sweep,
    sensitivity,
    completion,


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
