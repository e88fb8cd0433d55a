"""Numerical guards: stop a stage at the first NaN or Inf in a loss, gradient, reward or observation.

The message names the quantity and the iteration or step, so a diverging run fails where it
diverged; the failing stage leaves no folder at its key (see :func:`splatrl.pipeline.run_spec`).
"""

from __future__ import annotations

import math

import numpy as np


class NonFiniteError(FloatingPointError):
    """A quantity of a stage became NaN or infinite."""


def _finite(value) -> tuple[bool, str]:
    """(all finite?, a short description of the offending entries)."""
    if hasattr(value, "detach"):  # torch tensor, without importing torch here
        value = value.detach().cpu().numpy()
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return math.isfinite(value), repr(value)
    if isinstance(value, np.ndarray) and value.dtype.kind == "f" and math.isfinite(value.sum()):
        return True, ""  # a NaN or ±inf entry makes the sum non-finite (an overflow only takes the slow path)
    a = np.asarray(value, dtype=np.float64)
    bad = ~np.isfinite(a)
    if not bad.any():
        return True, ""
    idx = np.argwhere(bad)[:3].tolist() if a.ndim else []
    return False, f"{int(bad.sum())} of {a.size} entries non-finite (NaN: {int(np.isnan(a).sum())}, first at {idx})"


def check_finite(name: str, value, step: int | None = None, where: str = "") -> None:
    """Raise :class:`NonFiniteError` naming ``name`` (and ``step`` and ``where``) unless every
    entry of ``value`` (a number, array or tensor) is finite."""
    ok, what = _finite(value)
    if not ok:
        at = f" at step {step}" if step is not None else ""
        ctx = f" ({where})" if where else ""
        raise NonFiniteError(f"{name} is not finite{at}{ctx}: {what}")


def check_step(observation, reward, step: int, where: str = "env") -> None:
    """The RL environments' per-step check: observation and reward finite at ``step``."""
    check_finite("observation", observation, step, where)
    check_finite("reward", reward, step, where)
