seed: 8
gs:
  init_perturb_ulp: -1
