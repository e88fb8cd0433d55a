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
  wing_axis: z                # wings along the orbit normal (DESIGN.md); x/y selectable for sweeps
  panel_normal: x             # panel normals zenith/nadir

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

gs: {}
psnr_grid: {}
reward_model: {}
