# One row per stage of the registry (src/splatrl/pipeline/registry.py): the resources of its
# `<stage>_job` rule, which workflow/rules/stages.smk generates from this table, and its sizes on a
# SLURM cluster, from which workflow/scripts/slurm_profile.py writes the `set-resources` and
# `set-threads` of workflow/profiles/slurm/config.yaml (tests/test_slurm_profile.py checks that the
# profile is what this table gives, and that every stage has a row).
#
#   threads: cores (this machine's cores, lowered by Snakemake to --cores) or a number: what the
#            job claims from Snakemake's scheduler
#   uses:    cores (optional): the job's C kernels run on every core the run may use (this machine's
#            cores, at most --cores; on a cluster the CPUs of its allocation) while it claims only
#            `threads`. For the GS stages, whose kernels share their work dynamically (2 threads
#            beside a busy core are faster than 1: benchmarks/gs_train.py --busy 1), so that a
#            second job can start beside them and a free core is still used when none can; and
#            for lattice_gt, which the critical path waits for: a job claiming every core starts
#            only when no other job runs (at 180 s of the default run where it was ready at 11 s;
#            beside coarse_gs on the run's cores it took 16.9 s: docs/results/speed/).
#   local:   mem_mb, runtime [min] of a job at the default config (config/config.yaml)
#   est_s:   rough wall seconds of one job at the default config on 2 cores (the measured run of
#            docs/results/speed/; lattice_gt and psnr_grid by their measured share of the old psnr_grid):
#            the weights of the critical-path priorities Snakemake schedules by
#            (splatrl.pipeline.critical_path); no key depends on them
#   cluster: runtime [min], mem_mb, cpus_per_task, gpu (asks SLURM for one GPU: --gres=gpu:1), sized
#            for the paper's scale (config/paper.yaml: 30,000 GS iterations, 256 px, up to 200k
#            Gaussians); the smaller configs fit in them. Threads follow cpus_per_task there.
#   report:  category (and file patterns: default every PNG) of the stage folder in
#            `snakemake --report`; its caption is workflow/report/<stage>.rst. No report: none.
stages:
  target:                 # the procedural mesh: seconds
    threads: 1
    local: {mem_mb: 1000, runtime: 5}
    est_s: 3
    cluster: {runtime: 10, mem_mb: 2000, cpus_per_task: 1}
  dataset:                # 720 + eval ray-traced images at 256 px, one thread
    threads: 1
    local: {mem_mb: 4000, runtime: 30}
    est_s: 10
    cluster: {runtime: 60, mem_mb: 8000, cpus_per_task: 1}
    report: {category: Dataset}
  coarse_gs:              # 30,000 iterations, up to 200k Gaussians
    threads: 1
    uses: cores
    local: {mem_mb: 8000, runtime: 120}
    est_s: 50
    cluster: {runtime: 240, mem_mb: 32000, cpus_per_task: 8, gpu: true}
    report: {category: Coarse GS}
  lattice_gt:             # the lattice's ground truth, once per dataset: lit contexts x 200 views ray traced
    threads: 1            # on the critical path (psnr_grid reads it); see `uses` above
    uses: cores
    local: {mem_mb: 2000, runtime: 15}
    est_s: 12
    cluster: {runtime: 30, mem_mb: 8000, cpus_per_task: 8}
  psnr_grid:              # 24 contexts x 200 views: GS on the GPU, ground truth read from lattice_gt
    threads: 1
    uses: cores
    local: {mem_mb: 4000, runtime: 60}
    est_s: 28
    cluster: {runtime: 60, mem_mb: 16000, cpus_per_task: 8, gpu: true}
  fisher_grid:            # FisherRF's EIG on the lattice: H_train over the training views, one Fisher backward per lit pair (C kernels, CPU only)
    threads: 1
    uses: cores
    local: {mem_mb: 4000, runtime: 60}
    est_s: 180
    cluster: {runtime: 120, mem_mb: 16000, cpus_per_task: 8}
  reward_model:           # SH-MLP fit, 5000 epochs on 4800 samples: one thread (the fit runs single-threaded, a claimed second core idled)
    threads: 1
    local: {mem_mb: 2000, runtime: 30}
    est_s: 25
    cluster: {runtime: 30, mem_mb: 4000, cpus_per_task: 2}
    report: {category: Reward model}
  train_policy:           # PPO on small MLPs: one thread is fastest
    threads: 1
    local: {mem_mb: 3000, runtime: 60}
    est_s: 360
    cluster: {runtime: 120, mem_mb: 4000, cpus_per_task: 1}
    report: {category: Policies}
  rollout:                # one episode, 31 captures ray traced
    threads: 1
    local: {mem_mb: 3000, runtime: 20}
    est_s: 30
    cluster: {runtime: 30, mem_mb: 4000, cpus_per_task: 1}
  control:                # 31 captures ray traced (random, oracle or FisherRF's greedy: its lattice cameras kept, up to 1.5 GiB)
    threads: 1
    local: {mem_mb: 3000, runtime: 10}
    est_s: 15
    cluster: {runtime: 20, mem_mb: 4000, cpus_per_task: 1}
  refine:                 # the same training on the coarse set plus 31 or 62 captures
    threads: 1
    uses: cores
    local: {mem_mb: 8000, runtime: 120}
    est_s: 55
    cluster: {runtime: 240, mem_mb: 32000, cpus_per_task: 8, gpu: true}
    report: {category: Refined GS}
  mesh:                   # GS depth at 96 views + TSDF fusion
    threads: 1
    uses: cores
    local: {mem_mb: 4000, runtime: 30}
    est_s: 12
    cluster: {runtime: 60, mem_mb: 16000, cpus_per_task: 4, gpu: true}
    report: {category: Meshes}
  metrics:                # point sampling and nearest-neighbour distances
    threads: 1
    local: {mem_mb: 4000, runtime: 20}
    est_s: 12
    cluster: {runtime: 30, mem_mb: 8000, cpus_per_task: 1}
    report: {category: Metrics}
  table1:                 # Table 1, Fig. 8 depth maps
    threads: 1
    local: {mem_mb: 2000, runtime: 10}
    est_s: 20
    cluster: {runtime: 20, mem_mb: 8000, cpus_per_task: 1}
    report: {category: Table 1, patterns: ["{name,[^/]+}.png", "{name,table1}.csv", "{name,capture_sets}.csv"]}
  figures:
    threads: 1
    local: {mem_mb: 2000, runtime: 10}
    est_s: 25
    cluster: {runtime: 20, mem_mb: 4000, cpus_per_task: 1}
    report: {category: Figures}
  sweep_summary:          # bootstrap statistics over the seeds: seconds
    threads: 1
    local: {mem_mb: 2000, runtime: 15}
    est_s: 10
    cluster: {runtime: 15, mem_mb: 2000, cpus_per_task: 1}
    report: {category: Seed sweep}
  completion_summary:     # reads the runs' metrics.json: seconds
    threads: 1
    local: {mem_mb: 1000, runtime: 5}
    est_s: 2
    cluster: {runtime: 5, mem_mb: 1000, cpus_per_task: 1}
  mechanism:              # 24 Sun positions x 300 views ray traced at 64 px: a few minutes on 4 CPUs
    threads: cores
    local: {mem_mb: 2000, runtime: 20}
    est_s: 40
    cluster: {runtime: 30, mem_mb: 2000, cpus_per_task: 4}
  sensitivity_summary:    # bootstrap statistics per setting: seconds
    threads: 1
    local: {mem_mb: 2000, runtime: 15}
    est_s: 10
    cluster: {runtime: 15, mem_mb: 2000, cpus_per_task: 1}
    report: {category: Sensitivity study}

# Rules that run a command but are not stages (workflow/rules/publish.smk): their cluster sizes.
rules:
  paper:                  # copies files (a local rule would need the Snakefile; it is quick)
    cluster: {runtime: 5, mem_mb: 1000, cpus_per_task: 1}
