# Four factors, each paired with the base experiment on the same seeds (default science and scale):
#   snakemake --cores 2 sensitivity --configfile config/factors.yaml
# Overlay on config/config.yaml. Every setting is a config overlay merged onto the base and runs the
# whole experiment at each seed; stages a setting does not change keep their content keys, so each
# factor reruns only what it changes and shares the rest with the base (setting `default`, which is
# config/sweep.yaml's experiment at these seeds). Each setting also gets its geometry-only mechanism
# number (stage mechanism). The summary (results/sensitivity/) gives, per setting, the paired
# Splat-RL - coverage difference with its interval beside that mechanism number.
sensitivity:
  seeds: [4, 5, 6, 7, 8, 9]   # >= 5 paired seeds per factor: sweep seeds whose base experiment the machine that ran
                              # the factors had computed (a factor shares that base's jobs; a fresh machine recomputes them).
                              # Six, because at seed 5 the base's coverage-31 stops at 29 captures, which drops that seed
                              # from the Splat-RL-31 - coverage-31 pairs (seed 9 was added to a record that held 4-8)
  run: null
  settings:
    default: {}                                         # the base experiment
    refine_3x: {refine: {iterations: 9000}}             # (a) 3x the refinement iterations (3000 -> 9000)
    coverage_sun_90: {coverage: {sun_angle_deg: 90.0}}  # (b) the coverage rule's Sun angle loosened from 60 deg
    self_shadow: {target: {shade_dish_radius_m: 0.22}}  # (c) a boom-mounted dish shading the withheld wing near zenith Sun
    captures_no_depth: {refine: {capture_points: none}}  # (d) refined models initialised from the coarse set's depth only:
                                                        #     the captures supervise by their images alone
