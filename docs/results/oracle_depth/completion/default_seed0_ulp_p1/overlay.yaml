gs:
  init_perturb_ulp: 1
