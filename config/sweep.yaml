# Seed sweep of Table 1's experiment: `snakemake --cores 2 sweep --configfile config/sweep.yaml`.
# Overlay on config/config.yaml: the default science and scale (128 px, 3000 GS iterations, 600k
# decisions per policy), twenty seeds, each one whole experiment (dataset, coarse GS, every policy
# and control of src/splatrl/design.py, rollouts, refinements, meshes, metrics, Table 1), then the
# statistics (stage sweep_summary: paired t intervals and tests, Wilcoxon, Holm, IQM, probability of
# improvement, detectable differences) published to results/sweep/. At the 10-seed record's SD of
# the paired Chamfer difference (0.00099) twenty seeds detect about 5 % of coverage's Chamfer, ten
# about 9 %. About 35 CPU-minutes per seed on 2 cores (57 jobs); seeds are independent jobs, so a
# cluster runs them side by side (docs/cluster.md), and workflow/scripts/sweep_by_seed.py runs and
# records them one at a time on a small machine. The reduced-scale quick look is config/quick.yaml;
# the factors run on six of these seeds (config/factors.yaml: 4-9), sharing their jobs.
sweep:
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
