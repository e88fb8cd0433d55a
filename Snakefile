# splatrl: reconstruction-driven RL for satellite inspection. All logic lives in the package;
# rules call one `splatrl <stage>` subcommand each. Stage folders are content-hashed:
# results/<stage>/<key>/ (see src/splatrl/pipeline.py).
from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/data.smk"
include: "workflow/rules/gs.smk"
include: "workflow/rules/reward.smk"


rule all:
    input:
        path_of("reward_model"),
        path_of("coarse_gs"),
        path_of("dataset"),
    default_target: True
