"""Target velocity, shaped reward, glideslope and observations (Eq. 4.4-4.14), batched.

All functions are pure and take (B, 3) positions and velocities. Norms are written out
component by component so that every batch row is computed by the same elementwise
operations whatever B is (a condition of the vector-vs-single equality).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from lander.config import EnvConfig

Array = NDArray[np.float64]


def norm3(x: Array) -> Array:
    """Row norms of a (B, 3) array (a length-3 reduction: the same sum order for any B)."""
    return np.sqrt(np.add.reduce(x * x, axis=1))


def norm_xy(x: Array) -> Array:
    """Row norms of the first two columns of a (B, >=2) array."""
    return np.sqrt(x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1])


def target_velocity(
    position: Array, velocity: Array, v0_norm: Array, config: EnvConfig
) -> tuple[Array, Array]:
    """v_targ of Eq. 4.6-4.11 and t_go of Eq. 4.8.

    Above the aim altitude (15 m) the target points at the aim point with a magnitude that
    decays exponentially with t_go; below it the target is vertical.

    Args:
        position, velocity: (B, 3) state.
        v0_norm: (B,) speed at the start of each episode (Eq. 4.7).

    Returns:
        (v_targ (B, 3), t_go (B,)).
    """
    c = config
    high = position[:, 2] > c.target_altitude_m
    high_col = high[:, None]
    aim, offset_high, offset_low = _offsets(c)
    r_hat = np.where(high_col, position - aim, position * _Z_ONLY)  # Eq. 4.9
    v_hat = velocity + np.where(high_col, offset_high, offset_low)  # Eq. 4.10
    r_hat_norm = np.maximum(norm3(r_hat), c.norm_eps)
    t_go = r_hat_norm / np.maximum(norm3(v_hat), c.norm_eps)  # Eq. 4.8
    if c.target_velocity_profile == "polynomial":
        bounds = c.target_velocity_bounds_m
        r = position if bounds is None else np.clip(position, *np.asarray(bounds).T)
        return polynomial_target_velocity(r, c.target_velocity_coeffs), t_go
    tau = np.where(high, c.tau1_s, c.tau2_s)  # Eq. 4.11
    scale = (np.exp(-t_go / tau) - 1.0) * (v0_norm / r_hat_norm)  # Eq. 4.6
    return r_hat * scale[:, None], t_go


def polynomial_target_velocity(position: Array, coeffs: tuple[tuple[float, ...], ...]) -> Array:
    """Eq. A.1 per axis: v_targ_i = sum_d c_id r_i^d, d = 1 .. len(coeffs[i]), Horner form."""
    out = np.empty_like(position)
    for axis in range(3):
        r = position[:, axis]
        acc = np.zeros_like(r)
        for c in reversed(coeffs[axis]):
            acc = (acc + c) * r
        out[:, axis] = acc
    return out


_Z_ONLY = np.array([0.0, 0.0, 1.0])


@functools.lru_cache(maxsize=64)
def _offsets(config: EnvConfig) -> tuple[Array, Array, Array]:
    """The constant vectors of Eq. 4.9-4.10 for a config (cached: configs are frozen)."""
    return (
        config.target_altitude_m * _Z_ONLY,
        config.vhat_offset_high_mps * _Z_ONLY,
        config.vhat_offset_low_mps * _Z_ONLY,
    )


def glideslope_deg(position: Array) -> Array:
    """Glideslope angle atan(r_z / ||r_xy||) in degrees; 90 directly above the target."""
    return np.degrees(np.arctan2(position[:, 2], norm_xy(position)))


NO_GLIDESLOPE_DEG = 90.0
"""The glideslope of a state below the floor: the largest angle, so that it never binds."""


def above_floor(angle: Array, position: Array, floor_m: float) -> Array:
    """The glideslope ``angle`` of each state (:func:`glideslope_deg` of ``position``) where
    it is at or above ``floor_m``, :data:`NO_GLIDESLOPE_DEG` below it."""
    return np.where(position[:, 2] >= floor_m, angle, NO_GLIDESLOPE_DEG)


def success_condition(
    position: Array, velocity: Array, min_glideslope: Array, config: EnvConfig
) -> NDArray[np.bool_]:
    """The kappa term's condition of Eq. 4.4: a soft, accurate landing inside the cone."""
    c = config
    return (
        (position[:, 2] < 0.0)
        & (norm3(position) < c.r_lim_m)
        & (norm3(velocity) < c.v_lim_mps)
        & (min_glideslope >= c.gs_lim_deg)
    )


def shaped_reward(
    velocity: Array,
    v_targ: Array,
    thrust_norm: Array,
    success: NDArray[np.bool_],
    config: EnvConfig,
) -> Array:
    """Eq. 4.4 for the state after a step and the thrust magnitude commanded in it."""
    c = config
    return (
        c.alpha * norm3(velocity - v_targ)
        + (c.beta / c.max_thrust_norm_n) * thrust_norm
        + c.eta
        + c.kappa * success
    )


def observe(
    position: Array,
    velocity: Array,
    mass: Array,
    v_targ: Array,
    t_go: Array,
    config: EnvConfig,
) -> NDArray[np.float32]:
    """The shaped (Eq. 4.12) or raw (Eq. 4.13-4.14) observation, float32, (B, obs_dim)."""
    if config.observation == "shaped":
        obs = np.empty((position.shape[0], 5), dtype=np.float32)
        obs[:, 0:3] = velocity - v_targ
        obs[:, 3] = t_go
        obs[:, 4] = position[:, 2]
        return obs
    obs = np.empty((position.shape[0], 7), dtype=np.float32)
    scale = np.asarray(config.raw_scale)
    obs[:, 0:3] = position * scale[0:3]
    obs[:, 3:6] = velocity * scale[3:6]
    obs[:, 6] = mass * scale[6]
    return obs


__all__ = [
    "glideslope_deg",
    "norm3",
    "norm_xy",
    "observe",
    "polynomial_target_velocity",
    "shaped_reward",
    "success_condition",
    "target_velocity",
]
