# Iteration-2 completion study: `snakemake --cores 2 completion --configfile config/completion.yaml`.
# Overlay on config/config.yaml (the default science and scale). Per seed and per float-level
# perturbation (gs.init_perturb_ulp: +1 and -1 ulp of the initial Gaussian means, each of which
# changes every model's bytes as another machine's floats do) the chain up to the second Splat-RL
# rollout: coarse GS, its reward map, policy 1, rollout 1, splatrl-31, its reward map, policy 2,
# rollout 2. 20 runs; stage completion_summary counts how many reach 62 images.
completion:
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  perturb_ulp: [1, -1]
