"""Pure, batched numpy functions for the 3-DOF powered-descent dynamics (Eq. 4.1-4.3).

Every function takes arrays with a leading batch dimension B and returns new arrays; none
holds state. The stateful environments in :mod:`lander.env` and :mod:`lander.vector` call
these and nothing else for the physics, which is why a vectorised environment reproduces
single environments number for number.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lander.config import EnvConfig

Array = NDArray[np.float64]


def derivatives(
    position: Array, velocity: Array, mass: Array, force: Array, gravity: Array, mdot: Array
) -> tuple[Array, Array, Array]:
    """Right-hand side of Eq. 4.1-4.3: (r', v', m') for a total non-gravity force."""
    del position  # the field is uniform: r does not enter the dynamics
    return velocity, force / mass[:, None] + gravity, -mdot


def rk4_reference(
    position: Array,
    velocity: Array,
    mass: Array,
    thrust: Array,
    disturbance: Array,
    gravity: Array,
    alpha_t: float,
    dt: float,
    substeps: int,
) -> tuple[Array, Array, Array]:
    """Textbook RK4 over one control interval (kept as the reference for the tests)."""
    force = thrust + disturbance
    mdot = alpha_t * np.sqrt(np.sum(thrust * thrust, axis=1))
    h = dt / substeps
    r, v, m = position, velocity, mass
    for _ in range(substeps):
        k1 = derivatives(r, v, m, force, gravity, mdot)
        k2 = derivatives(
            r + 0.5 * h * k1[0], v + 0.5 * h * k1[1], m + 0.5 * h * k1[2], force, gravity, mdot
        )
        k3 = derivatives(
            r + 0.5 * h * k2[0], v + 0.5 * h * k2[1], m + 0.5 * h * k2[2], force, gravity, mdot
        )
        k4 = derivatives(r + h * k3[0], v + h * k3[1], m + h * k3[2], force, gravity, mdot)
        r = r + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        m = m + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    return r, v, m


def rk4_weights(dt: float, substeps: int) -> tuple[Array, float, float]:
    """Weights that turn RK4 over one control step into sums over the mass nodes.

    With thrust and disturbance held over the step the acceleration a(t) = F / m(t) + g
    depends on time only through m(t) = m0 - mdot t. Classic RK4 with S substeps of
    h = dt / S therefore only ever evaluates a at the half-substep nodes t_j = j h / 2,
    j = 0 .. 2S, and the step is linear in those accelerations:

        dv_s = h / 6 (a_2s + 4 a_2s+1 + a_2s+2)
        dr_s = h v_s + h^2 / 6 (a_2s + 2 a_2s+1),   v_s = v_0 + sum_{i<s} dv_i

    Summed over the substeps, Delta v = F sum_j wv_j / m_j + g sum_j wv_j and
    Delta r = dt v_0 + F sum_j wr_j / m_j + g sum_j wr_j.

    Returns:
        ((2S+1, 2) array [wv, wr], sum of wv, sum of wr).
    """
    h = dt / substeps
    wv = np.zeros(2 * substeps + 1)
    wr = np.zeros(2 * substeps + 1)
    for s in range(substeps):
        dv = np.zeros_like(wv)
        dv[2 * s : 2 * s + 3] += (h / 6.0) * np.array([1.0, 4.0, 1.0])
        wv += dv
        wr += h * (substeps - 1 - s) * dv  # dv_s enters every later substep's h v_j
        wr[2 * s : 2 * s + 2] += (h * h / 6.0) * np.array([1.0, 2.0])
    return np.stack([wv, wr], axis=1), float(wv.sum()), float(wr.sum())


_WEIGHTS: dict[tuple[float, int], tuple[Array, Array, float, float]] = {}


def _cached_weights(dt: float, substeps: int) -> tuple[Array, Array, float, float]:
    key = (dt, substeps)
    if key not in _WEIGHTS:
        w, gv, gr = rk4_weights(dt, substeps)
        nodes = np.arange(2 * substeps + 1, dtype=np.float64) * (0.5 * dt / substeps)
        _WEIGHTS[key] = (w, nodes, gv, gr)
    return _WEIGHTS[key]


def step_dynamics(
    position: Array,
    velocity: Array,
    mass: Array,
    thrust: Array,
    disturbance: Array,
    gravity: Array,
    alpha_t: float,
    dt: float,
    substeps: int,
    thrust_norm: Array | None = None,
) -> tuple[Array, Array, Array]:
    """Advance (r, v, m) by one control interval with thrust and disturbance held constant.

    Classic RK4 with ``substeps`` equal substeps, evaluated through the node weights of
    :func:`rk4_weights` rather than stage by stage: algebraically the same method (it equals
    :func:`rk4_reference` to rounding, tested) at a fraction of the operations. The sums
    over nodes use ``cumsum``, whose order is sequential for every row, so a row's result
    does not depend on the batch size.

    Args:
        position, velocity: (B, 3) arrays, m and m/s.
        mass: (B,) array, kg.
        thrust, disturbance: (B, 3) forces, N.
        gravity: (3,) acceleration, m/s^2.
        alpha_t: fuel rate, kg/(N s).
        dt: control interval, s.
        substeps: number of RK4 substeps.
        thrust_norm: ||thrust|| per row if already known.

    Returns:
        The new (position, velocity, mass).
    """
    weights, nodes, g_v, g_r = _cached_weights(dt, substeps)
    if thrust_norm is None:
        thrust_norm = np.sqrt(np.add.reduce(thrust * thrust, axis=1))
    mdot = alpha_t * thrust_norm
    m_nodes = mass[:, None] - mdot[:, None] * nodes  # m(t_j), exact: m falls linearly
    sums = np.cumsum((1.0 / m_nodes)[:, :, None] * weights, axis=1)[:, -1]  # (B, 2)
    force = thrust + disturbance
    new_velocity = velocity + force * sums[:, 0:1] + gravity * g_v
    new_position = position + dt * velocity + force * sums[:, 1:2] + gravity * g_r
    return new_position, new_velocity, m_nodes[:, -1]


# ------------------------------------------------------------------- random components


def sample_initial_state(rng: np.random.Generator, config: EnvConfig) -> tuple[Array, Array, float]:
    """Draw (position, velocity, mass) from the configured distribution (Tables 4.1, 6.6)."""
    c = config
    if c.init_distribution == "uniform":
        position = rng.uniform(c.init_position_low_m, c.init_position_high_m)
        velocity = rng.uniform(c.init_velocity_low_mps, c.init_velocity_high_mps)
        mass = float(rng.uniform(c.init_mass_low_kg, c.init_mass_high_kg))
    else:
        position = rng.normal(c.init_position_mean_m, c.init_position_std_m)
        velocity = rng.normal(c.init_velocity_mean_mps, c.init_velocity_std_mps)
        mass = float(rng.normal(c.init_mass_mean_kg, c.init_mass_std_kg))
    return np.asarray(position, dtype=np.float64), np.asarray(velocity, dtype=np.float64), mass


def n_disturbance_knots(config: EnvConfig) -> int:
    """Number of 1 s samples that cover an episode (one past the end, for interpolation)."""
    horizon_s = config.max_steps * config.dt_s
    return int(np.ceil(horizon_s / config.disturbance_interval_s)) + 2


def interpolate_knots(knots: Array, t_s: Array, interval_s: float) -> Array:
    """Linear interpolation of samples taken every ``interval_s`` at times ``t_s``.

    Args:
        knots: (K, 3) samples at t = 0, interval, 2 interval, ...
        t_s: (T,) query times within [0, (K - 1) interval].

    Returns:
        (T, 3) interpolated values.
    """
    u = t_s / interval_s
    idx = np.minimum(np.floor(u).astype(np.int64), knots.shape[0] - 2)
    frac = (u - idx)[:, None]
    return knots[idx] * (1.0 - frac) + knots[idx + 1] * frac


def sample_disturbance(rng: np.random.Generator, config: EnvConfig) -> Array:
    """Disturbance force applied at each control step of one episode, (max_steps, 3).

    Samples are drawn from N(mean, std) per axis every ``disturbance_interval_s`` and
    linearly interpolated to the start of each control step (§6.3.1); the value is held over
    the step like the thrust, and reported in ``info["disturbance"]``. With zero std no
    random numbers are drawn, so undisturbed scenarios share the initial-state stream.
    """
    c = config
    mean = np.asarray(c.disturbance_mean_n)
    if not any(s > 0 for s in c.disturbance_std_n):
        return np.broadcast_to(mean, (c.max_steps, 3)).copy()
    knots = rng.normal(mean, c.disturbance_std_n, size=(n_disturbance_knots(c), 3))
    t_s = np.arange(c.max_steps, dtype=np.float64) * c.dt_s
    return interpolate_knots(knots, t_s, c.disturbance_interval_s)


__all__ = [
    "derivatives",
    "interpolate_knots",
    "n_disturbance_knots",
    "rk4_reference",
    "rk4_weights",
    "sample_disturbance",
    "sample_initial_state",
    "step_dynamics",
]
