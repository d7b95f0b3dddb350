"""Discrete and continuous thrust actions (§4.2.4, §5.4.2) and their validation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lander.config import EnvConfig


class ActionError(ValueError):
    """An action that is not in the action space; the message says what is allowed."""


def axis_levels(config: EnvConfig) -> tuple[NDArray[np.float64], ...]:
    """Thrust levels of each axis, newtons.

    x and y: linspace(-tmax_xy, tmax_xy, n). z: from 0 to tz_max through tz_mid at the
    middle of the range, i.e. {0, Tz_mid, Tz_max} for n = 3 and linspace(0, Tz_max, n) when
    Tz_mid = 0.5 Tz_max (the default).
    """
    nx, ny, nz = config.n_levels
    x = np.linspace(-config.tmax_xy_n, config.tmax_xy_n, nx)
    y = np.linspace(-config.tmax_xy_n, config.tmax_xy_n, ny)
    u = np.linspace(0.0, 1.0, nz)
    z = np.interp(u, [0.0, 0.5, 1.0], [0.0, config.tz_mid, config.tz_max_n])
    return x, y, z


@dataclass(frozen=True)
class ActionSet:
    """The discrete action table: row ``i_x * n_y * n_z + i_y * n_z + i_z`` is its thrust."""

    thrust_n: NDArray[np.float64]  # (n_actions, 3)

    @classmethod
    def from_config(cls, config: EnvConfig) -> ActionSet:
        x, y, z = axis_levels(config)
        grid = np.stack(np.meshgrid(x, y, z, indexing="ij"), axis=-1).reshape(-1, 3)
        grid.setflags(write=False)
        return cls(grid)

    @property
    def n(self) -> int:
        return int(self.thrust_n.shape[0])


def _is_integer_array(a: NDArray[np.generic]) -> bool:
    return a.dtype.kind in "iu"


def check_discrete(action: object, n_actions: int, batch: int | None = None) -> NDArray[np.int64]:
    """Validate discrete action(s) and return them as an int64 array of shape (batch,).

    Args:
        action: an integer (single env) or an integer array of shape (batch,).
        n_actions: size of the action space.
        batch: None for a single env, else the number of envs.

    Raises:
        ActionError: for a non-integer, out-of-range or wrongly shaped action.
    """
    if batch is None and type(action) is int and 0 <= action < n_actions:
        return np.array([action])  # fast path for the common case
    a = np.asarray(action)
    want = "an integer" if batch is None else f"an integer array of shape ({batch},)"
    if a.dtype == np.bool_ or not _is_integer_array(a):
        raise ActionError(
            f"discrete action must be {want} in [0, {n_actions - 1}], got {action!r} "
            f"(dtype {a.dtype})"
        )
    expected_shape: tuple[int, ...] = () if batch is None else (batch,)
    if a.shape != expected_shape and not (batch is None and a.shape == (1,)):
        raise ActionError(f"discrete action must be {want}, got shape {a.shape}")
    a = a.reshape(-1).astype(np.int64)
    bad = (a < 0) | (a >= n_actions)
    if bad.any():
        raise ActionError(
            f"discrete action out of range: got {a[bad].tolist()}, allowed 0..{n_actions - 1}"
        )
    return a


def check_continuous(action: object, batch: int | None = None) -> NDArray[np.float64]:
    """Validate continuous action(s); return them clipped to [-1, 1] as (batch, 3) float64.

    Raises:
        ActionError: for a wrong shape or a NaN / infinite component.
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ActionError(f"continuous action must be numeric, got {action!r}") from exc
    expected = (3,) if batch is None else (batch, 3)
    if a.shape != expected:
        raise ActionError(f"continuous action must have shape {expected}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ActionError(f"continuous action must be finite, got {a.tolist()}")
    return np.clip(a, -1.0, 1.0).reshape(-1, 3)


def continuous_to_thrust(action: NDArray[np.float64], config: EnvConfig) -> NDArray[np.float64]:
    """Map clipped actions in [-1, 1]^3 to T_x, T_y in [-tmax_xy, tmax_xy], T_z in [0, tz_max]."""
    thrust = np.empty_like(action)
    thrust[:, 0:2] = action[:, 0:2] * config.tmax_xy_n
    thrust[:, 2] = (action[:, 2] + 1.0) * (0.5 * config.tz_max_n)
    return thrust


__all__ = [
    "ActionError",
    "ActionSet",
    "axis_levels",
    "check_continuous",
    "check_discrete",
    "continuous_to_thrust",
]
