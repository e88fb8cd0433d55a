$schema: "http://json-schema.org/draft-07/schema#"
title: splatrl configuration
description: >
  Every key of the experiment. Unknown keys, missing keys (each object's `required`, which
  splatrl.config.check_schema enforces as written: every key is required, since no code holds a
  default), wrong types and out-of-range values stop the run before any job. The paper's value of
  each parameter is noted in config/config.yaml.
type: object
additionalProperties: false
required: [seed, target, orbit, render, dataset, env, coverage, gs, psnr_grid, geo_grid, fisher_grid, reward_model, ppo,
           rollout, refine, mesh, metrics, sweep, completion, sensitivity, iteration2]
definitions:
  axis: {type: string, enum: [x, y, z]}
  posint: {type: integer, minimum: 1}
  nonnegint: {type: integer, minimum: 0}
  posnum: {type: number, exclusiveMinimum: 0}
properties:
  seed:
    description: Master seed; every stage that draws random numbers reads it (part of its key).
    type: integer
    minimum: 0
  target:
    type: object
    additionalProperties: false
    required: [bus_diameter_m, bus_height_m, span_m, wing_width_m, wing_gap_m, panel_thickness_m, wing_axis, panel_normal, shade_dish_radius_m]
    properties:
      bus_diameter_m: {type: number, minimum: 0.1, maximum: 10}
      bus_height_m: {type: number, minimum: 0.1, maximum: 10}
      span_m: {type: number, minimum: 0.2, maximum: 50}
      wing_width_m: {type: number, minimum: 0.05, maximum: 10}
      wing_gap_m: {type: number, minimum: 0.0, maximum: 2}
      panel_thickness_m: {type: number, minimum: 0.001, maximum: 0.5}
      wing_axis: {$ref: "#/definitions/axis"}
      panel_normal: {$ref: "#/definitions/axis"}
      shade_dish_radius_m: {type: number, minimum: 0.0, maximum: 5}
  orbit:
    type: object
    additionalProperties: false
    required: [altitude_m, sun_longitude_deg, sun_elevation_deg]
    properties:
      altitude_m: {type: number, minimum: 100000, maximum: 100000000}
      sun_longitude_deg: {type: number, minimum: -360, maximum: 360}
      sun_elevation_deg: {type: number, minimum: -90, maximum: 90}
  render:
    type: object
    additionalProperties: false
    required: [shininess, shadow_bias]
    properties:
      shininess: {type: number, minimum: 1, maximum: 10000}
      shadow_bias: {type: number, minimum: 0, maximum: 0.1}
  dataset:
    type: object
    additionalProperties: false
    required: [n_sun_contexts, n_train, withheld_fraction, width, height, camera_distance_m, n_eval_per_context, eval_seed]
    properties:
      n_sun_contexts: {type: integer, minimum: 2, maximum: 360}
      n_train: {type: integer, minimum: 1, maximum: 100000}
      withheld_fraction: {type: number, minimum: 0, exclusiveMaximum: 1}
      width: {type: integer, minimum: 8, maximum: 4096}
      height: {type: integer, minimum: 8, maximum: 4096}
      camera_distance_m: {type: number, minimum: 2, maximum: 1000}
      n_eval_per_context: {type: integer, minimum: 1, maximum: 10000}
      eval_seed: {type: integer, minimum: 0}
  env:
    description: Inspection sMDP shared by the Splat-RL and coverage environments (splatrl.env.EnvConfig).
    type: object
    additionalProperties: false
    required: [r_collision_m, r_inspect_m, r_keepin_m, init_r_min_m, init_r_max_m, init_velocity,
               init_velocity_sigma_mps, dv_max_mps, tau_min_s, tau_max_s, capture_threshold, novelty_deg,
               budget, max_orbits, collision_penalty, escape_penalty, coast_check_dt_s, sun_table_size]
    properties:
      r_collision_m: {type: number, exclusiveMinimum: 0}
      r_inspect_m: {type: number, exclusiveMinimum: 0}
      r_keepin_m: {type: number, exclusiveMinimum: 0}
      init_r_min_m: {type: number, exclusiveMinimum: 0}
      init_r_max_m: {type: number, exclusiveMinimum: 0}
      init_velocity: {type: string, enum: [drift_free, rest]}
      init_velocity_sigma_mps: {type: number, minimum: 0}
      dv_max_mps: {type: number, exclusiveMinimum: 0}
      tau_min_s: {type: number, exclusiveMinimum: 0}
      tau_max_s: {type: number, exclusiveMinimum: 0}
      capture_threshold: {type: number, minimum: -1, exclusiveMaximum: 1}
      novelty_deg: {type: number, minimum: 0, maximum: 180}
      budget: {type: integer, minimum: 1}
      max_orbits: {type: number, exclusiveMinimum: 0}
      collision_penalty: {type: number, minimum: 0}
      escape_penalty: {type: number, minimum: 0}
      coast_check_dt_s: {type: number, minimum: 0}
      sun_table_size: {type: integer, minimum: 16}
  coverage:
    description: Coverage-baseline waypoint rule (splatrl.env.CoverageConfig).
    type: object
    additionalProperties: false
    required: [n_waypoints, view_angle_deg, sun_angle_deg]
    properties:
      n_waypoints: {type: integer, minimum: 1}
      view_angle_deg: {type: number, exclusiveMinimum: 0, maximum: 180}
      sun_angle_deg: {type: number, exclusiveMinimum: 0, maximum: 180}
  gs:
    description: Gaussian-splatting training (splatrl.gs.GSConfig); shared by the coarse model and refinements.
    type: object
    additionalProperties: false
    required: [iterations, appearance, sh_degree, sh_degree_interval, sun_vis_degree, specular_exponent, init,
               init_points, init_perturb_ulp, init_opacity, lr_means, lr_means_final, lr_scales, lr_quats, lr_opacities, lr_color,
               lr_sh_rest, lr_normals, lr_sun_vis, lr_specular, ssim_lambda, densify_from, densify_until,
               densify_interval, densify_grad_threshold, percent_dense, prune_opacity, prune_scale,
               prune_screen_px, opacity_reset_interval, max_gaussians, backend, threads, log_interval,
               eval_interval, checkpoint_interval]
    properties:
      iterations: {type: integer, minimum: 1}
      appearance: {type: string, enum: [sun, sh]}
      sh_degree: {type: integer, minimum: 0, maximum: 3}
      sh_degree_interval: {type: integer, minimum: 1}
      sun_vis_degree: {type: integer, minimum: 0, maximum: 4}
      specular_exponent: {type: number, exclusiveMinimum: 0}
      init: {type: string, enum: [depth, random]}
      init_points: {type: integer, minimum: 1}
      init_perturb_ulp: {type: integer, minimum: -64, maximum: 64}
      init_opacity: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      lr_means: {type: number, exclusiveMinimum: 0}
      lr_means_final: {type: number, exclusiveMinimum: 0}
      lr_scales: {type: number, exclusiveMinimum: 0}
      lr_quats: {type: number, exclusiveMinimum: 0}
      lr_opacities: {type: number, exclusiveMinimum: 0}
      lr_color: {type: number, exclusiveMinimum: 0}
      lr_sh_rest: {type: number, exclusiveMinimum: 0}
      lr_normals: {type: number, exclusiveMinimum: 0}
      lr_sun_vis: {type: number, exclusiveMinimum: 0}
      lr_specular: {type: number, exclusiveMinimum: 0}
      ssim_lambda: {type: number, minimum: 0, maximum: 1}
      densify_from: {type: integer, minimum: 0}
      densify_until: {type: integer, minimum: 0}
      densify_interval: {type: integer, minimum: 1}
      densify_grad_threshold: {type: number, exclusiveMinimum: 0}
      percent_dense: {type: number, exclusiveMinimum: 0}
      prune_opacity: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      prune_scale: {type: number, exclusiveMinimum: 0}
      prune_screen_px: {type: number}
      opacity_reset_interval: {type: integer, minimum: 1}
      max_gaussians: {type: integer, minimum: 1}
      backend: {type: string, enum: [auto, cpu, torch, gsplat]}
      threads: {type: integer, minimum: 0}
      log_interval: {type: integer, minimum: 1}
      eval_interval: {type: integer, minimum: 0}
      checkpoint_interval: {type: integer, minimum: 0}
  psnr_grid:
    description: PSNR grid of a GS model over Sun contexts x view directions (splatrl.reward.PSNRGridConfig).
    type: object
    additionalProperties: false
    required: [n_views, psnr_low_db, psnr_high_db, measure, width, height]
    properties:
      n_views: {type: integer, minimum: 1, maximum: 100000}
      psnr_low_db: {type: number}
      psnr_high_db: {type: number}
      measure: {enum: [image, target]}
      width: {type: [integer, "null"], minimum: 8, maximum: 4096}
      height: {type: [integer, "null"], minimum: 8, maximum: 4096}
  geo_grid:
    description: Geometric error grid on the PSNR grid's lattice, the reward of splatrl-geo (splatrl.reward.GeoGridConfig).
    type: object
    additionalProperties: false
    required: [depth_tol, alpha_threshold, error_low, error_high, median_bins]
    properties:
      depth_tol: {type: number, exclusiveMinimum: 0, maximum: 1}
      alpha_threshold: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      error_low: {type: number, minimum: 0, exclusiveMaximum: 1}
      error_high: {type: number, exclusiveMinimum: 0, maximum: 1}
      median_bins: {type: integer, minimum: 2, maximum: 64}
  fisher_grid:
    description: FisherRF's expected information gain on the PSNR grid's lattice, the reward of splatrl-fisher (splatrl.reward.FisherGridConfig).
    type: object
    additionalProperties: false
    required: [prior_lambda, exclude, reward_low_quantile, reward_high_quantile]
    properties:
      prior_lambda: {type: number, exclusiveMinimum: 0}
      exclude:
        type: array
        uniqueItems: true
        items: {type: string, enum: [means, log_scales, quats, opacity_logits, albedo_logits, normals, sun_vis, specular_logits, sh_rest, sh_dc]}
      reward_low_quantile: {type: number, minimum: 0, exclusiveMaximum: 1}
      reward_high_quantile: {type: number, exclusiveMinimum: 0, maximum: 1}
  reward_model:
    description: Sun-conditioned SH MLP, eqs. (5)-(6) (splatrl.reward.RewardModelConfig).
    type: object
    additionalProperties: false
    required: [degree, hidden, layers, lr, weight_decay, epochs, val_contexts, eclipse_gate]
    properties:
      degree: {type: integer, minimum: 0, maximum: 8}
      hidden: {type: integer, minimum: 1, maximum: 4096}
      layers: {type: integer, minimum: 1, maximum: 32}
      lr: {type: number, exclusiveMinimum: 0}
      weight_decay: {type: number, minimum: 0}
      epochs: {type: integer, minimum: 1}
      val_contexts: {type: array, items: {type: integer, minimum: 0}, uniqueItems: true}
      eclipse_gate: {type: boolean}
  ppo:
    description: sMDP PPO settings shared by every policy (splatrl.rl.config.PPOConfig).
    type: object
    additionalProperties: false
    required: [total_timesteps, n_envs, n_steps, batch_size, n_epochs, learning_rate, gae_lambda, clip_range, ent_coef, vf_coef, max_grad_norm, beta, net_arch, eval_episodes, eval_seed, threads, implementation, checkpoint_interval]
    properties:
      total_timesteps: {type: integer, minimum: 1}
      n_envs: {type: integer, minimum: 1, maximum: 256}
      n_steps: {type: integer, minimum: 2}
      batch_size: {type: integer, minimum: 2}
      n_epochs: {type: integer, minimum: 1}
      learning_rate: {type: number, exclusiveMinimum: 0}
      gae_lambda: {type: number, minimum: 0, maximum: 1}
      clip_range: {type: number, exclusiveMinimum: 0}
      ent_coef: {type: number, minimum: 0}
      vf_coef: {type: number, minimum: 0}
      max_grad_norm: {type: number, exclusiveMinimum: 0}
      beta: {type: number, minimum: 0}
      net_arch: {type: array, items: {type: integer, minimum: 1}, minItems: 1}
      eval_episodes: {type: integer, minimum: 1}
      eval_seed: {type: integer, minimum: 0}
      threads: {type: integer, minimum: 1}
      implementation: {enum: [numpy, sb3, c]}
      checkpoint_interval: {type: integer, minimum: 0}
  rollout:
    description: The deterministic evaluation episode whose captures refine the GS model (splatrl.rl.config.RolloutConfig).
    type: object
    additionalProperties: false
    required: [extra_orbits, completion_actions, dense_dt_s, shortfall]
    properties:
      extra_orbits: {type: number, minimum: 0}
      completion_actions: {enum: [deterministic, sampled]}
      dense_dt_s: {type: number, exclusiveMinimum: 0}
      shortfall: {enum: [fail, record]}
  refine:
    description: GS refinement on the coarse set plus policy captures; every other setting is the gs section's.
    type: object
    additionalProperties: false
    required: [iterations, capture_points, sfm]
    properties:
      iterations: {type: [integer, "null"], minimum: 1}
      capture_points: {enum: [sfm, depth, none]}
      sfm:
        type: object
        additionalProperties: false
        required: [max_pair_angle_deg, coarse_neighbours, min_inliers, max_reproj_error_px, min_track_length]
        properties:
          max_pair_angle_deg: {type: number, exclusiveMinimum: 0, maximum: 180}
          coarse_neighbours: {type: integer, minimum: 0}
          min_inliers: {type: integer, minimum: 1}
          max_reproj_error_px: {type: number, exclusiveMinimum: 0}
          min_track_length: {type: integer, minimum: 2}
  mesh:
    description: TSDF meshes of the GS models and the ground-truth floor (splatrl.recon.MeshConfig).
    type: object
    additionalProperties: false
    required: [n_views, width, height, depth, median_bins, alpha_threshold, voxel_size, truncation, min_views]
    properties:
      n_views: {type: integer, minimum: 1, maximum: 100000}
      width: {type: [integer, "null"], minimum: 8, maximum: 4096}
      height: {type: [integer, "null"], minimum: 8, maximum: 4096}
      depth: {type: string, enum: [median, expected]}
      median_bins: {type: integer, minimum: 2, maximum: 1024}
      alpha_threshold: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      voxel_size: {type: number, exclusiveMinimum: 0, maximum: 0.1}
      truncation: {type: number, exclusiveMinimum: 0, maximum: 0.5}
      min_views: {type: integer, minimum: 1}
  metrics:
    description: Surface metrics of a TSDF mesh against the ground truth (splatrl.recon.MetricsConfig).
    type: object
    additionalProperties: false
    required: [n_points, fscore_threshold, withheld_part]
    properties:
      n_points: {type: integer, minimum: 100, maximum: 100000000}
      fscore_threshold: {type: number, exclusiveMinimum: 0, maximum: 1}
      withheld_part: {type: string, minLength: 1}
  sweep:
    description: >
      Seed sweep and its statistics (splatrl.stats.SweepConfig): the experiment once per seed, then
      IQM, bootstrap CIs, paired Wilcoxon tests and probabilities of improvement over the seeds.
      Empty seeds: no sweep (the plan is the one experiment at `seed`).
    type: object
    additionalProperties: false
    required: [seeds, bootstrap_reps, confidence, bootstrap_seed, significance, primary_metric]
    properties:
      seeds:
        type: array
        items: {type: integer, minimum: 0}
        uniqueItems: true
      bootstrap_reps: {type: integer, minimum: 100, maximum: 1000000}
      confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      bootstrap_seed: {type: integer, minimum: 0}
      significance: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      primary_metric: {type: string}  # one of splatrl.design.METRICS (a rule of splatrl.validation)
  completion:
    description: >
      Completion study of the second Splat-RL iteration (stage completion_summary): the chain up to
      the iteration-2 rollout per seed and per float-level perturbation (gs.init_perturb_ulp).
      Empty seeds: no study.
    type: object
    additionalProperties: false
    required: [seeds, perturb_ulp]
    properties:
      seeds:
        type: array
        items: {type: integer, minimum: 0}
        uniqueItems: true
      perturb_ulp:
        type: array
        items: {type: integer, minimum: -64, maximum: 64}
        uniqueItems: true
        minItems: 1
  sensitivity:
    description: >
      One-factor-at-a-time sensitivity study (planned by splatrl.pipeline.sensitivity_jobs): per setting (a
      named config overlay), the experiment at each seed and the geometric mechanism number; stage
      sensitivity_summary. Empty settings: no study.
    type: object
    additionalProperties: false
    required: [seeds, settings, run, mechanism]
    properties:
      seeds:
        type: array
        items: {type: integer, minimum: 0}
        uniqueItems: true
      settings:
        type: object
        propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
        additionalProperties: {type: object}
      run:
        type: [array, "null"]
        items: {type: string}
        uniqueItems: true
      mechanism:
        type: object
        additionalProperties: false
        required: [n_contexts, n_views, image_size, wing_lit_min]
        properties:
          n_contexts: {type: integer, minimum: 1, maximum: 3600}
          n_views: {type: integer, minimum: 1, maximum: 100000}
          image_size: {type: integer, minimum: 8, maximum: 1024}
          wing_lit_min: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
  iteration2:
    description: The second Splat-RL iteration. Read by the plan only (it decides train_policy_splatrl_2's inputs), so toggling it reruns nothing of the first iteration.
    type: object
    additionalProperties: false
    required: [warm_start, start, prior_views]
    properties:
      warm_start: {type: boolean}
      start: {type: string, enum: [random, continue]}
      prior_views: {type: boolean}
