"""Fitting the polynomial target velocity of Appendix A (Eq. A.1) to optimal trajectories."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from lander.config import ConfigError
from lander.guidance.problem import Trajectory


def fit_target_velocity(
    positions: ArrayLike, velocities: ArrayLike, degrees: Sequence[int] = (2, 3, 2)
) -> tuple[tuple[float, ...], ...]:
    """Least-squares fit of v_i = sum_{d=1..D_i} c_id r_i^d per axis (no constant term).

    Args:
        positions, velocities: (M, 3) samples (every node of every trajectory).
        degrees: polynomial degree per axis (Appendix A: 2 in x and z, 3 in y).

    Returns:
        Coefficients in the form ``EnvConfig.target_velocity_coeffs`` reads:
        per axis (c_1, ..., c_D).

    Raises:
        ConfigError: for a degree below 1, or fewer samples than coefficients.
    """
    r = np.asarray(positions, dtype=np.float64)
    v = np.asarray(velocities, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3 or r.shape != v.shape:
        raise ConfigError(f"positions and velocities must both be (M, 3), got {r.shape}, {v.shape}")
    if len(degrees) != 3 or any(int(d) != d or d < 1 for d in degrees):
        raise ConfigError(f"degrees = {tuple(degrees)!r} is invalid; allowed: three integers >= 1")
    if not (np.isfinite(r).all() and np.isfinite(v).all()):
        raise ConfigError("positions and velocities must be finite")
    coeffs = []
    for axis, degree in enumerate(degrees):
        if r.shape[0] < degree:
            raise ConfigError(
                f"degrees[{axis}] = {degree} needs at least {degree} samples, got {r.shape[0]}"
            )
        x = r[:, axis]
        design = np.stack([x**d for d in range(1, int(degree) + 1)], axis=1)
        scale = np.abs(design).max(axis=0)  # r^3 reaches 1e10: scale the columns
        scale[scale == 0] = 1.0
        sol, *_ = np.linalg.lstsq(design / scale, v[:, axis], rcond=None)
        coeffs.append(tuple(float(c) for c in sol / scale))
    return tuple(coeffs)


def fit_from_trajectories(
    trajectories: Sequence[Trajectory], degrees: Sequence[int] = (2, 3, 2)
) -> tuple[tuple[float, ...], ...]:
    """:func:`fit_target_velocity` over every node of the solved trajectories."""
    ok = [t for t in trajectories if t.ok]
    if not ok:
        raise ConfigError("no solved trajectory to fit")
    return fit_target_velocity(
        np.concatenate([t.position for t in ok]), np.concatenate([t.velocity for t in ok]), degrees
    )


def coefficients_table(fitted: tuple[tuple[float, ...], ...]) -> str:
    """Markdown: the fitted coefficients beside Table A.1's."""
    from lander.config import TABLE_A1_COEFFS

    lines = [
        "| axis | c_3 | c_2 | c_1 | Table A.1 c_3 | c_2 | c_1 |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, ours, theirs in zip("xyz", fitted, TABLE_A1_COEFFS, strict=True):
        pad = list(ours) + [0.0] * (3 - len(ours))
        lines.append(
            f"| {name} | {pad[2]:.4g} | {pad[1]:.4g} | {pad[0]:.4g} | "
            f"{theirs[2]:.4g} | {theirs[1]:.4g} | {theirs[0]:.4g} |"
        )
    return "\n".join(lines)


__all__ = ["coefficients_table", "fit_from_trajectories", "fit_target_velocity"]
