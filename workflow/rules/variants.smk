# One target rule per planned job that is not a stage's own name, e.g. `refine_splatrl_62`,
# `rollout_coverage`, `train_policy_splatrl_2`, `psnr_grid_splatrl_31` (list: `splatrl plan`).
for _name in [n for n in JOBS if n not in STAGE_NAMES]:

    rule:
        name:
            _name
        input:
            path_of(_name),
