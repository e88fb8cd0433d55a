# Seed sweep of Table 1's experiment: `snakemake --cores 2 sweep --configfile config/sweep.yaml`.
# Overlay on config/config.yaml: the default science and scale (128 px, 3000 GS iterations, 600k
# decisions per policy), ten seeds, each one whole experiment (dataset, coarse GS, both policies,
# rollouts, controls, 5 refinements, meshes, metrics, Table 1), then the statistics (stage
# sweep_summary: paired t intervals and tests, Wilcoxon, Holm, IQM, probability of improvement,
# detectable differences) published to results/sweep/. Ten seeds make the smallest two-sided
# paired Wilcoxon p 2/2^10 = 0.002 (five seeds cannot go below 0.0625). About 21 CPU-minutes per
# seed on 2 cores; seeds are independent jobs, so a cluster runs them side by side (docs/cluster.md).
# The reduced-scale quick look is config/quick.yaml; the factors run on five of these seeds
# (config/factors.yaml: 4-8), sharing their jobs.
sweep:
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
