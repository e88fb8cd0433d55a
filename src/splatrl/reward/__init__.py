"""Reconstruction-error reward: PSNR grid (eqs. 9–10), real SH basis (eq. 4), Sun-conditioned SH model (eqs. 5–6).

Modules: ``sh`` (basis), ``psnr`` (eqs. 9–10 and the grid loop), ``model`` (the MLP, its numpy
inference and fit), ``baselines`` (static SH, interpolated per-context SH), ``config`` (typed stage
configs), ``stage`` (``run_psnr_grid``, ``run_reward_model``).
"""

from splatrl.reward.model import SHRewardModel, eclipse_sun_x, fit_sh_reward_model
from splatrl.core.sh import real_sh_basis

__all__ = ["SHRewardModel", "eclipse_sun_x", "fit_sh_reward_model", "real_sh_basis"]
