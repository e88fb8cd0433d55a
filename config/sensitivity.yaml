# Sensitivity study, one factor at a time:
#   snakemake --cores 2 sensitivity --configfile config/quick.yaml config/sensitivity.yaml
# Overlay on config/config.yaml (+ config/quick.yaml for the reduced scale). Each setting below is a
# config overlay merged onto the base; every setting gets its geometry-only mechanism number (stage
# mechanism: of the (view, Sun) pairs that see the withheld wing lit, the fraction the coverage rule
# admits), and each setting of `run` (null: all) the whole experiment at each seed. Stages a setting
# does not change keep their content keys, so they are shared with the base experiment, the seed
# sweep and the other settings (e.g. coverage_sun_90 reruns only what the coverage rule reaches).
# On 2 cores each setting costs up to 3 x ~10 CPU-minutes at config/quick.yaml's scale; on a cluster they
# all run at once (docs/cluster.md). To run a subset here, list it in an extra overlay, e.g.
#   printf 'sensitivity:\n  run: [default, coverage_sun_90]\n' > /tmp/run.yaml
#   snakemake --cores 2 sensitivity --configfile config/quick.yaml config/sensitivity.yaml /tmp/run.yaml
sensitivity:
  seeds: [0, 1, 2]            # at least 3 seeds per setting
  run: null
  settings:
    default: {}                                          # the base configuration (wings along z, 5/6 withheld, 20/35 dB, 60 deg)
    wing_axis_y: {target: {wing_axis: y}}                # wings along-track instead of the orbit normal (panel normals still zenith)
    withheld_1_2: {dataset: {withheld_fraction: 0.5}}    # withheld cone over 1/2 of the sphere
    withheld_2_3: {dataset: {withheld_fraction: 0.6666666666666666}}  # 2/3 (the default is 5/6)
    bounds_15_30: {psnr_grid: {psnr_low_db: 15.0, psnr_high_db: 30.0}}  # reward's dB bounds lowered 5 dB
    bounds_25_40: {psnr_grid: {psnr_low_db: 25.0, psnr_high_db: 40.0}}  # raised 5 dB
    coverage_sun_90: {coverage: {sun_angle_deg: 90.0}}   # the coverage rule's Sun angle loosened from 60 deg
    refine_3x: {refine: {iterations: 4500}}              # 3x the refinement iterations of config/quick.yaml (1500)
    error_target: {psnr_grid: {measure: target}}         # PSNR over target pixels only (not dominated by the background)
    beta_30: {orbit: {sun_elevation_deg: 30.0}}          # Sun 30 deg out of the orbital plane
    self_shadow: {target: {shade_dish_radius_m: 0.22}}   # a boom-mounted dish shading the withheld wing near zenith Sun
