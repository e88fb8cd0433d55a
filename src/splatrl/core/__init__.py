"""Shared math with one home: real SH basis, image PSNR, sphere lattices, thread policy.

The lowest layer of the package: it imports nothing from ``splatrl`` except :mod:`splatrl.core`.
"""
