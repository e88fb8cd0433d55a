# Quick look at reduced scale: `snakemake --cores 2 sweep --configfile config/quick.yaml`.
# Overlay on config/config.yaml. Five seeds, each one whole experiment (dataset, coarse GS, both
# policies, rollouts, controls, 5 refinements, meshes, metrics, Table 1), then the statistics
# (stage sweep_summary) published to results/sweep/. Sized so the sweep fits about two hours on 2
# idle cores (estimate in docs/cluster.md): every change below trades accuracy for time and is the
# same for every model and seed, so the comparisons between models stay matched. Science settings
# are the default's: withheld fraction, reward bounds (20/35 dB), coverage rule (30/60 deg, 100
# waypoints), budget (31 captures), novelty (10 deg), orbit, PPO discount. This is not Table 1's
# experiment (config/sweep.yaml is): use it to try a change, not to answer the paper's question.
sweep:
  seeds: [0, 1, 2, 3, 4]      # 5 seeds: the fewest for which a paired Wilcoxon test can say anything (min p 0.0625)

dataset:
  width: 96                   # 128 -> 96 px: ~0.56x the pixels of every GS iteration, PSNR grid and capture render
  height: 96

gs:                           # 3000 -> 1500 iterations: each of the 6 GS trainings per seed (coarse + 5 refinements)
  iterations: 1500            # takes about half as long; the schedule below is halved with it
  sh_degree_interval: 250     # 500 -> 250 (the SH degree still reaches 3 by iteration 750)
  densify_from: 250           # 500 -> 250
  densify_until: 1000         # 2000 -> 1000: densification over the same share of the schedule
  opacity_reset_interval: 500  # 1000 -> 500

psnr_grid:
  n_views: 100                # 200 -> 100 view directions per Sun context (24 x 100 = 2400 samples, still
                              # ~6 per SH coefficient per lit context for the degree-4 reward model); 5 grids per seed,
                              # lattice spacing ~20 deg > the 10 deg novelty, so oracle-31 still finds 31 views

ppo:
  total_timesteps: 300000     # 600k -> 300k decisions per policy: 3 policies per seed at ~1.7 min instead of ~3.5


mesh:
  voxel_size: 0.0067          # x D = 11.9 mm: about half the 96-px pixel footprint at the target, as 0.005 is at 128 px
  truncation: 0.02            # x D, 3 voxels as in the default
