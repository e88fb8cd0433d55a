# Test scale: the whole DAG in a few minutes on 2 cores (tests/test_e2e.py).
# Overlay on config/config.yaml: `snakemake --cores 2 all --configfile config/tiny.yaml`.
dataset:
  n_sun_contexts: 8
  n_train: 60
  width: 48
  height: 48
  n_eval_per_context: 3
gs:
  iterations: 150
  init_points: 800
  sh_degree_interval: 50
  densify_from: 50
  densify_until: 120
  densify_interval: 25
  opacity_reset_interval: 100
  max_gaussians: 3000
  log_interval: 25
  checkpoint_interval: 50
psnr_grid:
  n_views: 40
reward_model:
  epochs: 300
  val_contexts: [0, 4]        # the tiny run has 8 Sun contexts
env:                          # a short, gentle episode: the barely trained tiny policies must finish it
  budget: 8                   # 8 captures per rollout keep the tiny chain short
  max_orbits: 1.0             # then the completion rule (forced captures) takes over
  tau_min_s: 200.0            # long coasts: few decisions per orbit, views change between them
  dv_max_mps: 0.001           # and a tiny policy cannot fly out of the keep-in sphere
  init_velocity_sigma_mps: 0.0  # drift-free starts (bounded relative orbits)
  init_r_max_m: 60.0
  novelty_deg: 2.0            # a tiny bounded orbit repeats its views: the second rollout needs room
ppo:
  implementation: numpy       # not the default c: at this scale the c path's second Splat-RL rollout made 7 of its
                              # 8 captures (commit 740b6e2; the tiny orbit repeats its views); the numpy path's runs
                              # make their budget. The c path runs end to end in tests/test_e2e.py's completion test
  total_timesteps: 24576
  n_steps: 512
  batch_size: 512
  n_epochs: 4
  eval_episodes: 3
  checkpoint_interval: 8192
rollout:
  extra_orbits: 5.0
mesh:
  n_views: 24
  voxel_size: 0.01            # 48 px: the pixel footprint at the target is 4.5 cm
  truncation: 0.03
metrics:
  n_points: 20000
