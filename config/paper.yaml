# The paper's scale (GPU or cluster). Overlay on config/config.yaml:
#   snakemake --cores N all --configfile config/paper.yaml [--profile workflow/profiles/slurm]
dataset:
  width: 256                  # the paper does not state its image size; 256 px is a GPU-scale choice
  height: 256
  n_eval_per_context: 16
