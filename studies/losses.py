"""Per-seed losses of a learning curve (Eq. 4.19, 4.20)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def area_loss(returns: ArrayLike) -> float:
    """Eq. 4.19: minus the trapezoidal area under the curve, per episode interval."""
    r = np.asarray(returns, dtype=np.float64)
    if r.size < 2:
        raise ValueError(f"area_loss needs at least 2 episodes, got {r.size}")
    return float(-np.sum((r[:-1] + r[1:]) / 2.0) / (r.size - 1))


def reward_loss(returns: ArrayLike, last_n: int = 500) -> float:
    """Eq. 4.20: minus the mean return of the last ``last_n`` episodes (all, if fewer)."""
    r = np.asarray(returns, dtype=np.float64)
    if r.size == 0 or last_n < 1:
        raise ValueError(f"reward_loss needs episodes and last_n >= 1 (got {r.size}, {last_n})")
    return float(-np.mean(r[-last_n:]))


__all__ = ["area_loss", "reward_loss"]
