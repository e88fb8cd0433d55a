# Test scale: the whole DAG in a few minutes on 2 cores (tests/test_e2e.py).
# Overlay on config/config.yaml: `snakemake --cores 2 all --configfile config/tiny.yaml`.
dataset:
  n_sun_contexts: 8
  n_train: 60
  width: 48
  height: 48
  n_eval_per_context: 3
