seed: 0
target:
  bus_diameter_m: 0.79
  bus_height_m: 0.69
  span_m: 1.78
  wing_width_m: 0.55
  wing_gap_m: 0.06
  panel_thickness_m: 0.025
  wing_axis: z
  panel_normal: x
  shade_dish_radius_m: 0.0
orbit:
  altitude_m: 400000.0
  sun_longitude_deg: 0.0
  sun_elevation_deg: 0.0
render:
  shininess: 40.0
  shadow_bias: 0.0001
dataset:
  n_sun_contexts: 24
  n_train: 720
  withheld_fraction: 0.8333333333333334
  width: 128
  height: 128
  camera_distance_m: 20.0
  n_eval_per_context: 8
  eval_seed: 12345
env:
  r_collision_m: 1.0
  r_inspect_m: 250.0
  r_keepin_m: 1000.0
  init_r_min_m: 8.0
  init_r_max_m: 250.0
  init_velocity: drift_free
  init_velocity_sigma_mps: 0.01
  dv_max_mps: 0.1
  tau_min_s: 10.0
  tau_max_s: 300.0
  capture_threshold: 0.0
  novelty_deg: 10.0
  budget: 31
  max_orbits: 10.0
  collision_penalty: 1.0
  escape_penalty: 1.0
  coast_check_dt_s: 30.0
  sun_table_size: 3600
coverage:
  n_waypoints: 100
  view_angle_deg: 30.0
  sun_angle_deg: 60.0
gs:
  iterations: 3000
  appearance: sun
  sh_degree: 3
  sh_degree_interval: 500
  sun_vis_degree: 2
  specular_exponent: 32.0
  init: depth
  init_points: 5000
  init_perturb_ulp: 0
  init_opacity: 0.1
  lr_means: 0.00016
  lr_means_final: 1.6e-06
  lr_scales: 0.005
  lr_quats: 0.001
  lr_opacities: 0.05
  lr_color: 0.0025
  lr_sh_rest: 0.000125
  lr_normals: 0.01
  lr_sun_vis: 0.025
  lr_specular: 0.005
  ssim_lambda: 0.2
  densify_from: 500
  densify_until: 2000
  densify_interval: 100
  densify_grad_threshold: 0.0002
  percent_dense: 0.01
  prune_opacity: 0.005
  prune_scale: 0.1
  prune_screen_px: 20.0
  opacity_reset_interval: 1000
  max_gaussians: 20000
  backend: auto
  threads: 0
  log_interval: 100
  eval_interval: 0
  checkpoint_interval: 500
psnr_grid:
  n_views: 200
  psnr_low_db: 20.0
  psnr_high_db: 35.0
  measure: image
  width: null
  height: null
geo_grid:
  depth_tol: 0.02
  alpha_threshold: 0.5
  error_low: 0.0
  error_high: 0.5
  median_bins: 16
fisher_grid:
  prior_lambda: 1.0e-06
  exclude: []
  reward_low_quantile: 0.05
  reward_high_quantile: 0.95
reward_model:
  degree: 4
  hidden: 64
  layers: 3
  lr: 0.003
  weight_decay: 1.0e-05
  epochs: 5000
  val_contexts:
  - 0
  - 6
  - 12
  - 18
  eclipse_gate: true
ppo:
  total_timesteps: 600000
  n_envs: 4
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  beta: 0.0001
  net_arch:
  - 64
  - 64
  eval_episodes: 50
  eval_seed: 777
  threads: 1
  implementation: numpy
  checkpoint_interval: 100000
rollout:
  extra_orbits: 10.0
  completion_actions: deterministic
  dense_dt_s: 10.0
  shortfall: record
refine:
  iterations: null
  capture_points: sfm
  sfm:
    max_pair_angle_deg: 30.0
    coarse_neighbours: 4
    min_inliers: 8
    max_reproj_error_px: 4.0
    min_track_length: 2
mesh:
  n_views: 96
  width: null
  height: null
  depth: median
  median_bins: 16
  alpha_threshold: 0.5
  voxel_size: 0.005
  truncation: 0.015
  min_views: 2
metrics:
  n_points: 100000
  fscore_threshold: 0.01
  withheld_part: wing_pos
sweep:
  seeds:
  - 0
  - 1
  - 2
  - 3
  - 4
  - 5
  - 6
  - 7
  - 8
  - 9
  - 10
  - 11
  - 12
  - 13
  - 14
  - 15
  - 16
  - 17
  - 18
  - 19
  bootstrap_reps: 2000
  confidence: 0.95
  bootstrap_seed: 0
  significance: 0.05
  primary_metric: chamfer
completion:
  seeds: []
  perturb_ulp:
  - 1
  - -1
sensitivity:
  seeds: []
  settings: {}
  run: null
  mechanism:
    n_contexts: 24
    n_views: 300
    image_size: 64
    wing_lit_min: 0.05
iteration2:
  warm_start: true
  prior_views: true
  start: continue
