# The paper's scale (GPU or cluster). Overlay on config/config.yaml:
#   snakemake --cores N all --configfile config/paper.yaml [--profile workflow/profiles/slurm]
dataset:
  width: 256                  # the paper does not state its image size; 256 px is a GPU-scale choice
  height: 256
  n_eval_per_context: 16
gs:                           # the paper: 30,000 iterations (3DGS schedule)
  # gs.backend stays "auto": CUDA is used when the job sees a GPU (gsplat if installed, else the
  # torch backend on CUDA), the C backend on CPU otherwise; benchmarks/README.md, section GPU.
  iterations: 30000
  sh_degree_interval: 1000
  densify_until: 15000
  opacity_reset_interval: 3000
  max_gaussians: 200000
  checkpoint_interval: 2000   # a killed 30000-iteration job loses at most 2000
