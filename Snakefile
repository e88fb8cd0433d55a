# splatrl: reconstruction-driven RL for satellite inspection. All logic lives in the package;
# rules call one `splatrl <stage>` subcommand each (generated from workflow/stages.yaml). Stage folders are content-hashed:
# results/<stage>/<key>/ (see src/splatrl/pipeline/).
from snakemake.utils import min_version

# The pinned numeric recipe (src/splatrl/core/numerics.py; docs/floats.md) goes
# into this process's environment, which every job inherits: local jobs, and SLURM jobs, which
# sbatch starts with --export=ALL. (Snakemake itself loaded numpy already; it computes no results.)
# SPLATRL_NUMERICS=native turns it off, for this run's jobs and keys alike.
from splatrl.core import numerics as _numerics

_numerics.apply()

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
