"""Per-seed losses of a learning curve (Eq. 4.19, 4.20)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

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


def seed_loss(returns: ArrayLike, kind: str, last_n: int = 500) -> float:
    """The loss of one seed's learning curve: ``area``, ``reward`` or ``reward_last_n``."""
    if kind == "area":
        return area_loss(returns)
    if kind == "reward":
        return reward_loss(returns, 500)
    if kind == "reward_last_n":
        return reward_loss(returns, last_n)
    raise ValueError(f"loss = {kind!r}; allowed: 'area', 'reward', 'reward_last_n'")


@dataclass(frozen=True)
class TrialLoss:
    """The trial's loss: the upper end of the bootstrap CI of the mean seed loss."""

    value: float
    mean: float
    ci_low: float
    ci_high: float


def bootstrap_random_state(study_seed: int, trial_number: int) -> np.random.Generator:
    """The bootstrap's generator, derived from the study seed and the trial number."""
    return np.random.default_rng([study_seed, trial_number])


def trial_loss(
    seed_losses: Sequence[float],
    random_state: np.random.Generator,
    method: str = "BCa",
    n_resamples: int = 9999,
    confidence: float = 0.95,
) -> TrialLoss:
    """Pessimistic loss of a trial: the upper bound of the CI of the mean over seeds.

    Raises:
        ValueError: for an empty or non-finite list (never average a NaN).
    """
    from scipy import stats  # here: a seed task needs only seed_loss, and scipy.stats loads slowly

    x = np.asarray(seed_losses, dtype=np.float64)
    if x.size == 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"trial_loss needs finite seed losses, got {x.tolist()}")
    mean = float(x.mean())
    if x.size == 1 or np.ptp(x) == 0.0:
        return TrialLoss(mean, mean, mean, mean)  # no spread: the interval is a point
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # BCa warns on tiny samples; the bounds stay finite
        res = stats.bootstrap(
            (x,),
            np.mean,
            n_resamples=n_resamples,
            confidence_level=confidence,
            method=method,
            random_state=random_state,
        )
    low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if not (np.isfinite(low) and np.isfinite(high)):
        res = stats.bootstrap(
            (x,),
            np.mean,
            n_resamples=n_resamples,
            confidence_level=confidence,
            method="percentile",
            random_state=random_state,
        )
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return TrialLoss(high, mean, low, high)


__all__ = [
    "TrialLoss",
    "area_loss",
    "bootstrap_random_state",
    "reward_loss",
    "seed_loss",
    "trial_loss",
]
