# splatrl: reconstruction-driven RL for satellite inspection. All logic lives in the package;
# rules call one `splatrl <stage>` subcommand each (generated from workflow/stages.yaml). Stage folders are content-hashed:
# results/<stage>/<key>/ (see src/splatrl/pipeline/).
from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/stages.smk"
include: "workflow/rules/variants.smk"
include: "workflow/rules/publish.smk"


rule all:
    input:
        [path_of(name) for name in JOBS],
        "results/paper",
    default_target: True
