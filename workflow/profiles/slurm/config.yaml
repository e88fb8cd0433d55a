# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm, in environment.lock).
#   snakemake --profile workflow/profiles/slurm --configfile config/paper.yaml all
# Set slurm_account/slurm_partition for your site (or pass --default-resources on the command line).
# The GS training and PSNR-grid rules ask for one GPU; the GS backend picks gsplat/CUDA when the
# job sees a GPU and gsplat is installed (pip install gsplat==1.5.3 with a CUDA build of torch).
executor: slurm
jobs: 50
latency-wait: 60
retries: 1
printshellcmds: true
default-resources:
  slurm_account: ""
  slurm_partition: ""
  runtime: 60
  mem_mb: 8000
  cpus_per_task: 2
set-resources:
  coarse_gs_job:
    runtime: 240
    mem_mb: 32000
    cpus_per_task: 8
    slurm_extra: "'--gres=gpu:1'"
  psnr_grid_job:
    runtime: 60
    cpus_per_task: 8
    slurm_extra: "'--gres=gpu:1'"
set-threads:
  coarse_gs_job: 8
  psnr_grid_job: 8
