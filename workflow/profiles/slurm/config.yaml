# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm, in environment.lock).
#   snakemake --profile workflow/profiles/slurm --configfile config/paper.yaml all
#   snakemake --profile workflow/profiles/slurm sweep --configfile config/quick.yaml   (seed sweep)
#   snakemake --profile workflow/profiles/slurm sensitivity --configfile config/quick.yaml config/sensitivity.yaml
# Set slurm_account/slurm_partition for your site here, or on the command line:
#   --default-resources slurm_account=<acct> slurm_partition=<part>     (docs/cluster.md)
# Every rule that runs a job is listed below with runtime [min], mem_mb [MB] and cpus_per_task,
# sized for the paper's scale (config/paper.yaml: 30,000 GS iterations, 256 px, up to 200k
# Gaussians); the smaller configs fit in them. They come from the stage table, workflow/stages.yaml
# (its `cluster` columns), written here by workflow/scripts/slurm_profile.py. GS training
# (coarse_gs_job, refine_job), the PSNR grids (psnr_grid_job) and the TSDF meshes (mesh_job, which
# renders GS depth) ask for one GPU; the GS backend picks gsplat/CUDA when the job sees a GPU and
# gsplat is installed (pip install gsplat==1.5.3 with a CUDA build of torch). Threads follow
# cpus_per_task (set-threads).
# `sweep`, `paper` (copying results) and the target rules run on the submitting host.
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
# --- generated from workflow/stages.yaml by workflow/scripts/slurm_profile.py; edit the table, not below ---
set-resources:
  target_job:
    runtime: 10
    mem_mb: 2000
    cpus_per_task: 1
  dataset_job:
    runtime: 60
    mem_mb: 8000
    cpus_per_task: 1
  coarse_gs_job:
    runtime: 240
    mem_mb: 32000
    cpus_per_task: 8
    slurm_extra: "'--gres=gpu:1'"
  lattice_gt_job:
    runtime: 30
    mem_mb: 8000
    cpus_per_task: 8
  psnr_grid_job:
    runtime: 60
    mem_mb: 16000
    cpus_per_task: 8
    slurm_extra: "'--gres=gpu:1'"
  fisher_grid_job:
    runtime: 120
    mem_mb: 16000
    cpus_per_task: 8
  reward_model_job:
    runtime: 30
    mem_mb: 4000
    cpus_per_task: 2
  train_policy_job:
    runtime: 120
    mem_mb: 4000
    cpus_per_task: 1
  rollout_job:
    runtime: 30
    mem_mb: 4000
    cpus_per_task: 1
  control_job:
    runtime: 20
    mem_mb: 4000
    cpus_per_task: 1
  refine_job:
    runtime: 240
    mem_mb: 32000
    cpus_per_task: 8
    slurm_extra: "'--gres=gpu:1'"
  mesh_job:
    runtime: 60
    mem_mb: 16000
    cpus_per_task: 4
    slurm_extra: "'--gres=gpu:1'"
  metrics_job:
    runtime: 30
    mem_mb: 8000
    cpus_per_task: 1
  table1_job:
    runtime: 20
    mem_mb: 8000
    cpus_per_task: 1
  figures_job:
    runtime: 20
    mem_mb: 4000
    cpus_per_task: 1
  sweep_summary_job:
    runtime: 15
    mem_mb: 2000
    cpus_per_task: 1
  completion_summary_job:
    runtime: 5
    mem_mb: 1000
    cpus_per_task: 1
  mechanism_job:
    runtime: 30
    mem_mb: 2000
    cpus_per_task: 4
  sensitivity_summary_job:
    runtime: 15
    mem_mb: 2000
    cpus_per_task: 1
  paper:
    runtime: 5
    mem_mb: 1000
    cpus_per_task: 1
set-threads:
  target_job: 1
  dataset_job: 1
  coarse_gs_job: 8
  lattice_gt_job: 8
  psnr_grid_job: 8
  fisher_grid_job: 8
  reward_model_job: 2
  train_policy_job: 1
  rollout_job: 1
  control_job: 1
  refine_job: 8
  mesh_job: 4
  metrics_job: 1
  table1_job: 1
  figures_job: 1
  sweep_summary_job: 1
  completion_summary_job: 1
  mechanism_job: 4
  sensitivity_summary_job: 1
  paper: 1
