# Test scale: the whole DAG in a few minutes on 2 cores (tests/test_e2e.py).
# Overlay on config/config.yaml: `snakemake --cores 2 all --configfile config/tiny.yaml`.
dataset:
  n_sun_contexts: 8
  n_train: 60
  width: 48
  height: 48
  n_eval_per_context: 3
psnr_grid:
  n_views: 40
reward_model:
  epochs: 300
  val_contexts: [0, 4]        # the tiny run has 8 Sun contexts
