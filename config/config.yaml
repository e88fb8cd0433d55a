# Default configuration: CPU scale, `snakemake --cores 2 all` finishes on a 2-core laptop.
# Each value the paper states carries "paper:" in its comment; config/paper.yaml restores the
# paper's scale where this file is smaller so it runs on 2 cores. Schema: workflow/schemas/.

seed: 0                       # master seed (stages that draw random numbers put it in their key)

target:                       # procedural ACRIMSAT-like spacecraft (NASA model not downloadable here)
  bus_diameter_m: 0.79        # ACRIMSAT bus, about 0.79 m across
  bus_height_m: 0.69          # about 0.69 m tall
  span_m: 1.78                # deployed span tip to tip, about 1.78 m: characteristic span D
  wing_width_m: 0.55
  wing_gap_m: 0.06
  panel_thickness_m: 0.025
  wing_axis: z                # wings along the orbit normal (docs/conventions.md); x/y selectable for sweeps
  panel_normal: x             # panel normals zenith/nadir
  shade_dish_radius_m: 0.0    # self-shadowing variant: a boom-mounted dish above the +wing (0 = none; sensitivity study)

orbit:
  altitude_m: 400000.0        # paper: circular 400 km, zero inclination
  sun_longitude_deg: 0.0      # Sun fixed inertially; at the target's zenith at true anomaly 0
  sun_elevation_deg: 0.0      # paper: Sun in the orbital plane (beta angle 0)

render:                       # ground-truth ray tracer (paper: PyTorch3D renders)
  shininess: 40.0             # Blinn-Phong exponent of panel/foil glints
  shadow_bias: 0.0001         # shadow-ray origin offset [m]

dataset:
  n_sun_contexts: 24          # paper: 24 Sun contexts, ~15 deg apart
  n_train: 720                # paper: 720 training images
  withheld_fraction: 0.8333333333333334  # paper: withheld region spans 5/6 of the sphere
  width: 128                  # image size sized for 2 cores (paper.yaml: 256)
  height: 128
  camera_distance_m: 20.0     # zoom framing: range only sets perspective
  n_eval_per_context: 8       # fixed evaluation views per lit context, full sphere
  eval_seed: 12345

env:                          # inspection sMDP, shared by both policies (paper: "Orbital and Inspection Environment")
  r_collision_m: 1.0          # paper: collision radius 1 m
  r_inspect_m: 250.0          # paper: inspection radius 250 m (captures need range <= it)
  r_keepin_m: 1000.0          # paper: keep-in sphere 1000 m
  init_r_min_m: 8.0           # paper: initial position in the 8-250 m shell
  init_r_max_m: 250.0
  init_velocity: drift_free   # mean initial velocity [0, -2 n x0, 0] (no secular drift); paper gives none
  init_velocity_sigma_mps: 0.01  # Gaussian noise per axis; paper gives none
  dv_max_mps: 0.1             # paper: impulse norm <= 0.1 m/s per decision
  tau_min_s: 10.0             # paper: coast 10..300 s
  tau_max_s: 300.0
  capture_threshold: 0.0      # paper: capture when the command exceeds the decision threshold
  novelty_deg: 10.0           # paper: novel when >= 10 deg from every earlier successful capture
  budget: 31                  # paper: 31 successful captures
  max_orbits: 10.0            # paper: ten-orbit duration limit
  collision_penalty: 1.0      # not given in the paper; the same in both envs
  escape_penalty: 1.0
  coast_check_dt_s: 30.0      # collision/keep-in also checked inside coasts
  sun_table_size: 3600        # SH coefficients tabulated over true anomaly (0.1 deg)

coverage:                     # baseline: Stephenson et al. / bsk_rl RSO inspection semantics
  n_waypoints: 100            # paper: 100 Fibonacci waypoints
  view_angle_deg: 30.0        # bsk_rl: instrument within 30 deg of the waypoint normal
  sun_angle_deg: 60.0         # paper: Sun within 60 deg of the normal

gs:                           # Gaussian splatting (3DGS recipe; the paper trains with Nerfstudio splatfacto)
  iterations: 3000            # paper: 30000 (config/paper.yaml); 3000 fits 5 min on 2 cores
  appearance: sun             # project choice: Sun-conditioned colour (albedo, normal, Sun visibility,
                              # specular + view SH residual); "sh" = plain static 3DGS colour
  sh_degree: 3                # 3DGS: 3
  sh_degree_interval: 500     # 3DGS: 1000 (shortened with the schedule)
  sun_vis_degree: 2
  specular_exponent: 32.0
  init: depth                 # back-projected training depth maps (the analogue of SfM points)
  init_points: 5000
  init_perturb_ulp: 0         # robustness studies: initial means moved by this many float32 ulps (0: none)
  init_opacity: 0.1           # 3DGS: 0.1
  lr_means: 0.00016           # 3DGS: 1.6e-4 x scene extent, exponential decay to 1.6e-6
  lr_means_final: 0.0000016
  lr_scales: 0.005            # 3DGS: 5e-3
  lr_quats: 0.001             # 3DGS: 1e-3
  lr_opacities: 0.05          # 3DGS/gsplat: 5e-2
  lr_color: 0.0025            # 3DGS: 2.5e-3
  lr_sh_rest: 0.000125        # 3DGS: 2.5e-3 / 20
  lr_normals: 0.01
  lr_sun_vis: 0.025
  lr_specular: 0.005
  ssim_lambda: 0.2            # 3DGS: L1 + D-SSIM with lambda 0.2
  densify_from: 500           # 3DGS: 500
  densify_until: 2000         # 3DGS: 15000 (shortened with the schedule)
  densify_interval: 100       # 3DGS: 100
  densify_grad_threshold: 0.0002  # 3DGS: 2e-4
  percent_dense: 0.01         # 3DGS: 0.01
  prune_opacity: 0.005        # 3DGS: 0.005
  prune_scale: 0.1            # 3DGS: 0.1 x scene extent
  prune_screen_px: 20.0       # 3DGS: 20 px
  opacity_reset_interval: 1000  # 3DGS: 3000 (shortened with the schedule)
  max_gaussians: 20000        # keeps the 2-core schedule bounded (paper.yaml: 200000)
  backend: auto               # cpu (compiled C) here; gsplat on CUDA when installed
  threads: 0                  # rasterizer threads; 0 = the job's thread count
  log_interval: 100
  eval_interval: 0
  checkpoint_interval: 500    # iterations between resumable checkpoints (job scratch folder); 0 = off
psnr_grid:                    # paper: "PSNR-Derived Reward", eqs. (9)-(10)
  n_views: 200                # paper: 200 full-sphere view directions per Sun context (24 x 200 = 4800 samples)
  psnr_low_db: 20.0           # paper: reward 1 at or below 20 dB
  psnr_high_db: 35.0          # paper: reward 0 at or above 35 dB
  measure: image              # paper: full-image PSNR; "target": PSNR over target pixels only (sensitivity study)
  width: null                 # null: the dataset's image size
  height: null

geo_grid:                     # geometric error on the PSNR grid's lattice (beyond the paper: the reward of splatrl-geo);
                              # error = share of the visible target that is lit under the Sun AND wrong in the GS model
  depth_tol: 0.02             # x D: wrong where the GS median depth is off by more than this (36 mm, ~2 pixel footprints)
  alpha_threshold: 0.5        # or where its opacity is below this (the mesh's threshold) on a ground-truth target pixel
  error_low: 0.0              # reward 0 at or below this error
  error_high: 0.5             # reward 1 at or above it (half the visible target lit and wrong)
  median_bins: 16             # depth bins of the GS median depth (as mesh.median_bins)

fisher_grid:                  # FisherRF's expected information gain (Jiang et al., ECCV 2024) on the PSNR grid's lattice
                              # (beyond the paper: the reward of splatrl-fisher, the scores of fisher-greedy)
  prior_lambda: 1.0e-6        # FisherRF: EIG = sum H_view / (H_train + lambda), its code's --reg_lambda 1e-6
  exclude: []                 # parameters left out (FisherRF's code leaves out rotations: [quats]); []: all
  reward_low_quantile: 0.05   # eq. (10)'s map on 10 log10(EIG): reward 0 at or below this quantile of the lit pairs
  reward_high_quantile: 0.95  # reward 1 at or above this one

reward_model:                 # paper: "Spherical-Harmonics", eqs. (5)-(6)
  degree: 4                   # paper: L = 4, 25 coefficients
  hidden: 64                  # paper: 3 hidden layers of width 64, SiLU
  layers: 3
  lr: 0.003                   # paper: AdamW, lr 3e-3
  weight_decay: 0.00001       # paper: weight decay 1e-5
  epochs: 5000                # paper: 5000 epochs, MSE
  val_contexts: [0, 6, 12, 18]  # paper: held-out Sun contexts {0, 6, 12, 18}
  eclipse_gate: true          # project choice: eclipsed Sun directions get zero coefficients and the MLP
                              # fits lit contexts only (paper: one MLP over all contexts = false); the fit
                              # report scores both

ppo:                          # sMDP PPO (paper: "Proximal Policy Optimization"; it gives no hyperparameters)
  total_timesteps: 600000     # decisions per policy; ~3.5 min on 2 cores
  n_envs: 4
  n_steps: 512                # 4 x 512 = 2048 per rollout (SB3 default)
  batch_size: 256
  n_epochs: 10                # SB3 default
  learning_rate: 0.0003       # SB3 default
  gae_lambda: 0.95            # SB3 default
  clip_range: 0.2             # SB3 default (eq. 7's epsilon)
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  beta: 0.0001                # paper: gamma_t = exp(-beta tau), beta = 1e-4 (eq. 8)
  net_arch: [64, 64]          # actor and critic MLPs (SB3 default)
  eval_episodes: 50           # evaluation episodes from random starts after training
  eval_seed: 777
  threads: 1
  implementation: c           # c: SB3's PPO algorithm and settings on the project's C kernels (equal in distribution,
                              # docs/results/ppo_equivalence_c/; ~3.4-3.8x stock SB3's decisions/s) | numpy: the same
                              # in numpy (docs/results/ppo_equivalence/; ~2.9-3.2x) | sb3: SB3's own arithmetic, bit for bit
  checkpoint_interval: 100000 # timesteps between resumable checkpoints (at rollout ends); 0 = off

rollout:                      # paper: "Matched-Budget Rollout and Reconstruction Update"
  extra_orbits: 10.0          # completion rule if a policy has not used its 31 captures by the time limit
  completion_actions: deterministic  # during the extra orbits: the policy's mean action | sampled from its distribution
  dense_dt_s: 10.0            # trajectory sampling for figures
  shortfall: record           # short of the budget even after the completion rule: record (the captures it got are
                              # written, the shortfall is in metrics.json, Table 1 marks the row with its real image
                              # count and the sweep leaves it out of paired comparisons) | fail (stop the run there)

refine:                       # paper: matched refinement settings for every refined model
  iterations: null            # null: gs.iterations (the coarse count)
  capture_points: sfm         # what the captures add to the initial points (the coarse set's depth points stand for the
                              # prior model): sfm (COLMAP triangulates the captured images at their known poses) |
                              # depth (ORACLE: the captures' ground-truth depth, a sensor the chaser does not carry; the
                              # earlier default) | none (captures supervise by their images alone; factor (d))
  sfm:                        # refine.capture_points: sfm (splatrl.gs.sfm); COLMAP's SIFT, matching and triangulator
    max_pair_angle_deg: 30.0  # pairs matched: view directions within this (captures among themselves, and each
    coarse_neighbours: 4      # capture with its nearest this many coarse views)
    min_inliers: 8            # verified matches a pair needs (COLMAP: 15; a textureless target gives 10-20 keypoints)
    max_reproj_error_px: 4.0  # COLMAP's default
    min_track_length: 2       # two-view tracks kept

mesh:                         # TSDF meshes (paper: TSDF fusion of GS depth; it gives no parameters)
  n_views: 96                 # full-sphere Fibonacci views, the same for every model (48 measured the same floor)
  width: null                 # null: the dataset's image size (128 px here)
  height: null
  depth: median               # median | expected: on the default coarse model median gave the same Chamfer, HD 0.112
                              # vs 0.164 D, F 0.600 vs 0.561, 5.8 vs 9.8 % of mesh points > 5 cm inside the bus
                              # (expected depth lands between a semi-transparent front and the surface behind)
  median_bins: 16             # depth bins of the median over [range - r, range + r] (2 raster passes; 8 bins: 1 pass,
                              # F-score 0.595 vs 0.600 on the default coarse model; 32 bins: the same at 2.4x the time)
  alpha_threshold: 0.5        # GS pixels with accumulated opacity below this are not fused
  voxel_size: 0.005           # x D = 8.9 mm, about half the 128-px pixel footprint at the target
  truncation: 0.015           # x D, 3 voxels; the ground-truth floor is 0.0022 D Chamfer with these
  min_views: 2                # voxels seen by fewer views are left out of the surface (drops single-view floaters)

metrics:                      # paper: eqs. (16)-(18), Chamfer / HD95 / HD normalized by the span D
  n_points: 100000            # points sampled on each surface (seeded by the top-level seed); paper gives none
  fscore_threshold: 0.01      # x D: F-score and withheld-wing completeness threshold (Tanks and Temples style)
  withheld_part: wing_pos     # the +wing, on which the withheld cone is centred

sweep:                        # seed sweep + statistics (`snakemake --cores 2 sweep --configfile config/sweep.yaml`)
  seeds: []                   # empty: `all` is the one experiment at `seed`; config/sweep.yaml lists 0-9 (this scale),
                              # config/quick.yaml 0-4 at a reduced scale
                              # (a non-empty list adds the whole experiment once per seed to every target, `all` too)
  bootstrap_reps: 2000        # bootstrap resamples per interval (rliable's examples use 2000+)
  confidence: 0.95            # confidence level of the bootstrap intervals
  bootstrap_seed: 0           # seed of the bootstrap resampling (the intervals are reproducible)
  significance: 0.05          # level the summary's sentences test the paired t-test p-values against
  primary_metric: chamfer     # each comparison's primary metric (paper's lead column); the others are Holm-adjusted

completion:                   # iteration-2 completion study (`snakemake --cores 2 completion --configfile
                              # config/completion.yaml`): the chain to the second Splat-RL rollout per seed and per
                              # float-level perturbation, and how many runs reach 62 images
  seeds: []                   # empty: no study; config/completion.yaml lists 10 seeds
  perturb_ulp: [1, -1]        # gs.init_perturb_ulp of each run (each changes every model's bytes)

sensitivity:                  # one factor at a time (`snakemake --cores 2 sensitivity --configfile config/quick.yaml
                              # config/sensitivity.yaml`): per setting, the experiment at each seed + a mechanism number
  seeds: []                   # seeds of every setting (config/sensitivity.yaml: [0, 1, 2])
  settings: {}                # name -> config overlay merged onto this config; empty: no study
  run: null                   # names of the settings to run (null: all); the rest are only planned by name
  mechanism:                  # geometry-only mechanism number (splatrl.stats.mechanism), per setting
    n_contexts: 24            # Sun positions over the orbit (eclipse left out)
    n_views: 300              # Fibonacci view directions at the dataset's camera range
    image_size: 64            # ray-traced pixels per side of each (view, Sun) pair
    wing_lit_min: 0.05        # a pair sees the withheld wing lit when its sunlit wing pixels >= 5 % of the target's

iteration2:                   # the second Splat-RL iteration (paper: "iterating once off an image set")
  warm_start: true            # its policy starts from the first policy's weights (false: from scratch). Measured
                              # at the default config, 600k steps each: on 50 episodes from random starts, from
                              # scratch did better (return 24.05, 50/50 complete, dV 10.0 m/s; warm start 23.43,
                              # 49/50, 14.5 m/s), but in the iteration-2 rollout itself, which starts where
                              # iteration 1 ended with its 31 views in the novelty buffer, the from-scratch policy
                              # made 19 of 31 captures in 20 orbits (forced captures included) while the warm-start
                              # policy made 31 in 1.5 orbits. Read by the plan only: toggling it reruns nothing of
                              # iteration 1
  prior_views: true           # the iteration-2 policy trains with iteration 1's 31 views in every episode's novelty
                              # buffer, the condition it is deployed in (false: an empty buffer). At config/quick.yaml's
                              # scale, seeds 0-4, iteration-2 captures false -> true: 24/31/28/8/31 -> 31/31/31/30/31
  start: continue             # continue: its training episodes start where iteration 1's rollout ended (state with the
                              # env's velocity noise, true anomaly), as its rollout does; implies prior_views.
                              # random: the env's random shell. Both are read by the plan only: toggling them reruns
                              # nothing of iteration 1. Completion measured in docs/floats.md
