"""The 10 m terminal descent (§6.3.3) and the full open-loop optimal baseline.

At the handover altitude the optimiser takes over from the agent: it plans from
[0, 0, h] with the agent's velocity and mass to r = v = 0 (the horizontal target is the
agent's own xy), with every constraint, and the plan is flown open loop through the
environment's dynamics, disturbances included.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from lander.config import EnvConfig
from lander.dynamics import (
    interpolate_knots,
    n_disturbance_knots,
    sample_initial_state,
    step_dynamics,
)
from lander.guidance.problem import GuidanceConfig, Trajectory
from lander.guidance.search import solve_min_fuel
from lander.reward import above_floor, glideslope_deg
from lander.vocabulary import FUEL, GLIDESLOPE_OK, SUCCESS, XY_POSITION, XY_VELOCITY, Z_VELOCITY

Array = NDArray[np.float64]


def _disturbance_for(traj: Trajectory, config: EnvConfig, rng: np.random.Generator) -> Array:
    """Disturbance per node interval, drawn like the env's (1 s samples, interpolated)."""
    if not any(s > 0 for s in config.disturbance_std_n):
        return np.broadcast_to(np.asarray(config.disturbance_mean_n), (len(traj.thrust), 3))
    knots = rng.normal(
        config.disturbance_mean_n, config.disturbance_std_n, size=(n_disturbance_knots(config), 3)
    )
    return interpolate_knots(knots, traj.t[:-1], config.disturbance_interval_s)


def fly_to_touchdown(
    traj: Trajectory, config: EnvConfig, disturbance: Array | None = None
) -> tuple[Array, Array, float, bool]:
    """Fly the planned acceleration open loop through the env's RK4 dynamics until touchdown.

    Like the env, the flight ends at the end of the first control interval with r_z <= 0
    (touchdown); a plan that ends above the ground ends there, not landed. The thrust of
    interval k is u_k times the lander's actual mass (see
    :func:`lander.guidance.demos.rollout_continuous`). Returns final position, velocity,
    fuel (kg) and whether r_z <= 0 was reached.
    """
    r, v = traj.position[:1].copy(), traj.velocity[:1].copy()
    m = traj.mass[:1].copy()
    dt = traj.t_f / len(traj.acceleration)
    g = np.asarray(config.gravity_mps2)
    landed = False
    for k, accel in enumerate(traj.acceleration):
        d = np.zeros((1, 3)) if disturbance is None else disturbance[k : k + 1]
        r, v, m = step_dynamics(
            r, v, m, accel[None] * m[:, None], d, g, config.alpha_t, dt, config.substeps
        )
        if r[0, 2] <= 0.0:
            landed = True
            break
    return r[0], v[0], float(traj.mass[0] - m[0]), landed


def _land(
    traj: Trajectory, config: EnvConfig, rng: np.random.Generator, offset_xy: Array
) -> dict[str, Any]:
    r, v, fuel, landed = fly_to_touchdown(traj, config, _disturbance_for(traj, config, rng))
    shift = np.array([offset_xy[0], offset_xy[1], 0.0])
    r = r + shift
    c = config
    # The planned states t < T, about the pad (a hand-over's plan lands below its start).
    states = traj.position[:-1] + shift
    angle = glideslope_deg(states)
    min_gs = float(above_floor(angle, states, c.gs_floor_m).min())
    min_gs_all = float(angle.min())
    return {
        XY_POSITION: float(math.hypot(r[0], r[1])),
        XY_VELOCITY: float(math.hypot(v[0], v[1])),
        Z_VELOCITY: float(abs(v[2])),
        FUEL: fuel,
        "landed": landed,
        SUCCESS: bool(landed and np.linalg.norm(r) < c.r_lim_m and np.linalg.norm(v) < c.v_lim_mps),
        "min_glideslope_deg": min_gs,
        GLIDESLOPE_OK: min_gs >= c.gs_lim_deg - 1e-6,
        "min_glideslope_all_deg": min_gs_all,
        "glideslope_ok_all": min_gs_all >= c.gs_lim_deg - 1e-6,
        "status": traj.status,
    }


def terminal_descent(
    position: Array,
    velocity: Array,
    mass: float,
    config: EnvConfig,
    guidance: GuidanceConfig | None = None,
    rng: np.random.Generator | None = None,
) -> dict[str, Any]:
    """Terminal statistics after the optimiser flies the last ``r_z`` metres.

    Args:
        position, velocity, mass: the agent's state at hand-over (r_z <= h).
        config: the environment (its disturbances are applied to the open-loop flight).

    Returns:
        The terminal statistics of the landing (``fuel_kg`` is the terminal phase's only);
        ``status`` is ``infeasible`` when no plan exists, in which case the lander is
        reported as it would touch down in free fall.
    """
    rng = rng or np.random.default_rng(0)
    g = guidance or GuidanceConfig(
        gs_lim_deg=config.gs_lim_deg, tz_max_n=config.tz_max_n, discretisation="exact", n_nodes=40
    )
    altitude = max(float(position[2]), 1e-3)
    speed = float(np.linalg.norm(velocity))
    t_hi = min(30.0, 0.98 * mass / (g.alpha_t * g.rho2_n))
    g = g.replace(t_min_s=max(0.2, altitude / max(speed, 1.0) * 0.3), t_max_s=t_hi)
    traj = solve_min_fuel([0.0, 0.0, altitude], velocity, mass, g)
    if not traj.ok:
        gravity = -config.gravity_mps2[2]
        vz = math.sqrt(velocity[2] ** 2 + 2 * gravity * altitude)  # free fall to the ground
        return {
            XY_POSITION: float(math.hypot(position[0], position[1])),
            XY_VELOCITY: float(math.hypot(velocity[0], velocity[1])),
            Z_VELOCITY: abs(vz),
            FUEL: 0.0,
            "landed": True,  # no thrust: it falls until r_z = 0
            SUCCESS: False,
            "min_glideslope_deg": math.nan,
            GLIDESLOPE_OK: False,
            "min_glideslope_all_deg": math.nan,
            "glideslope_ok_all": False,
            "status": traj.status,
        }
    return _land(traj, config, rng, np.asarray(position[:2], dtype=np.float64))


def open_loop_baseline(
    n_episodes: int, config: EnvConfig, seed: int = 0, guidance: GuidanceConfig | None = None
) -> pd.DataFrame:
    """Full-trajectory optimal open-loop flights from the env's initial-state distribution,
    with its disturbances (the baseline of Tables 6.5 and 6.8); one row per episode."""
    g = guidance or GuidanceConfig(
        gs_lim_deg=config.gs_lim_deg, tz_max_n=config.tz_max_n, discretisation="exact"
    )
    rng = np.random.default_rng(seed)
    rows = []
    for episode in range(n_episodes):
        r0, v0, m0 = sample_initial_state(rng, config)
        traj = solve_min_fuel(r0, v0, m0, g)
        row: dict[str, Any] = (
            _land(traj, config, rng, np.zeros(2)) if traj.ok else {"status": traj.status}
        )
        row["episode"] = episode
        rows.append(row)
    return pd.DataFrame(rows)


__all__ = ["open_loop_baseline", "terminal_descent"]
