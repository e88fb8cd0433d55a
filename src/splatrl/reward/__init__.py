"""Reconstruction-error reward: PSNR grid (eqs. 9–10), real SH basis (eq. 4), Sun-conditioned SH model (eqs. 5–6)."""
