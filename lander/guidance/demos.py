"""Demonstrations from optimal trajectories (thesis §5.2.2, Algorithm 2 lines 1-6).

For each initial condition: solve the minimum-fuel problem, discretise its thrust onto the
environment's action table with the velocity-error heuristic (Eq. 5.6-5.7), shift the
initial velocity and then position by the terminal errors (Eq. 5.8-5.9, hindsight), and
roll the discrete actions out in this project's own environment from the adjusted state,
so the stored transitions are exactly what an agent would see.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from lander.actions import axis_levels
from lander.config import EnvConfig, make_config
from lander.demo_file import Demonstrations, metadata_for
from lander.dynamics import step_dynamics
from lander.env import PoweredDescentEnv
from lander.guidance.problem import GuidanceConfig, Trajectory
from lander.guidance.search import solve_min_fuel
from lander.reward import glideslope_deg
from lander.vocabulary import XY_POSITION

Array = NDArray[np.float64]
MASS0_KG = 2000.0


def demo_initial_conditions() -> list[tuple[Array, Array]]:
    """The 33 initial states of §5.4.1: every corner of Table 5.1's box plus its centre."""
    rx, ry, vx, vy, vz = (
        (1000.0, 2000.0),
        (-1000.0, 1000.0),
        (-70.0, -10.0),
        (-30.0, 30.0),
        (-90.0, -70.0),
    )
    states = [
        (np.array([a, b, 2400.0]), np.array([c, d, e]))
        for a, b, c, d, e in itertools.product(rx, ry, vx, vy, vz)
    ]
    states.append((np.array([1500.0, 0.0, 2400.0]), np.array([-40.0, 0.0, -80.0])))
    return states


def rollout_continuous(
    traj: Trajectory, config: EnvConfig, disturbance: Array | None = None
) -> tuple[Array, Array, float]:
    """Fly the planned acceleration open loop through the env's RK4 dynamics.

    The thrust of node interval k is u_k times the lander's actual mass at t_k (the thesis
    Tz constraint makes the optimiser's mass model lossy, sigma > ||u||, so its own mass
    runs low; commanding its thrust verbatim would undershoot). ``disturbance`` is an
    optional (N, 3) force per interval. Returns final position, velocity and fuel (kg).
    """
    r, v = traj.position[:1].copy(), traj.velocity[:1].copy()
    m = traj.mass[:1].copy()
    dt = traj.t_f / len(traj.acceleration)
    g = np.asarray(config.gravity_mps2)
    for k, accel in enumerate(traj.acceleration):
        d = np.zeros((1, 3)) if disturbance is None else disturbance[k : k + 1]
        r, v, m = step_dynamics(
            r, v, m, accel[None] * m[:, None], d, g, config.alpha_t, dt, config.substeps
        )
    return r[0], v[0], float(traj.mass[0] - m[0])


def heuristic_action(
    thrust_opt: Array, dv: Array, levels: tuple[Array, ...], n_levels: tuple[int, int, int]
) -> int:
    """Eq. 5.6: per axis, floor the normalised optimal thrust onto the level grid and step up
    one level when the optimal velocity is ahead of the current one (delta v > 0)."""
    index = 0
    for axis in range(3):
        lv = levels[axis]
        n = n_levels[axis]
        a_bar = float(np.clip((thrust_opt[axis] - lv[0]) / (lv[-1] - lv[0]), 0.0, 1.0))
        i = math.floor(a_bar * (n - 1)) + (1 if dv[axis] > 0 else 0)
        i = min(max(i, 0), n - 1)
        index = index * n + i
    return index


def _fly(
    actions: list[int], r0: Array, v0: Array, m0: float, config: EnvConfig, table: Array
) -> tuple[Array, Array]:
    """Pure-dynamics flight of a fixed action sequence (no termination)."""
    r, v, m = r0[None].copy(), v0[None].copy(), np.array([m0])
    g = np.asarray(config.gravity_mps2)
    for a in actions:
        r, v, m = step_dynamics(
            r, v, m, table[[a]], np.zeros((1, 3)), g, config.alpha_t, config.dt_s, config.substeps
        )
    return r[0], v[0]


def heuristic_flight(
    traj: Trajectory,
    position: Array,
    velocity: Array,
    mass: float,
    env_config: EnvConfig,
    guidance: GuidanceConfig,
) -> tuple[list[int], Array, Array]:
    """Step (a): the heuristic of Eq. 5.6-5.7 closed loop from the optimal initial state.

    ``guidance.hindsight_horizon == "t_f"``: exactly round(t_f / dt) control steps of the
    env's dynamics (the flight may pass below r_z = 0 without stopping), so that the
    errors of Eq. 5.8-5.9 are those at t_f. ``"touchdown"``: in the env until the episode
    ends (touchdown or the step limit), the optimal velocity held at zero after t_f.
    Returns the actions and the final position and velocity.
    """
    env = PoweredDescentEnv(config=env_config)
    levels = axis_levels(env_config)
    dt = env_config.dt_s
    r = np.asarray(position, dtype=np.float64).copy()
    v = np.asarray(velocity, dtype=np.float64).copy()
    actions: list[int] = []

    def choose(k: int) -> int:
        t = k * dt
        thrust = traj.thrust_at(np.array([t]))[0]
        dv = traj.velocity_at(np.array([t + dt]))[0] - v  # Eq. 5.7
        return heuristic_action(thrust, dv, levels, env_config.n_levels)

    if guidance.hindsight_horizon == "t_f":
        table = env.actions.thrust_n
        g = np.asarray(env_config.gravity_mps2)
        rb, vb, mb = r[None], v[None], np.array([float(mass)])
        for k in range(round(traj.t_f / dt)):
            a = choose(k)
            actions.append(a)
            rb, vb, mb = step_dynamics(
                rb,
                vb,
                mb,
                table[[a]],
                np.zeros((1, 3)),
                g,
                env_config.alpha_t,
                dt,
                env_config.substeps,
            )
            v = vb[0]
        return actions, rb[0].copy(), vb[0].copy()
    env.reset(
        seed=0,
        options={"initial_state": {"position": position, "velocity": velocity, "mass": mass}},
    )
    info: dict[str, Any] = {"position": r, "velocity": v}
    for k in range(env_config.max_steps):
        a = choose(k)
        actions.append(a)
        _, _, terminated, truncated, info = env.step(a)
        v = info["velocity"]
        if terminated or truncated:
            break
    return actions, np.asarray(info["position"]).copy(), np.asarray(info["velocity"]).copy()


@dataclass
class DemoRecord:
    """One demonstration: its optimal trajectory, discretisation and stored transitions."""

    initial_position: Array
    initial_velocity: Array
    trajectory: Trajectory
    heuristic_position_error_m: float
    """||r|| where the heuristic's own flight from the optimal initial state ends."""
    adjusted_position: Array
    adjusted_velocity: Array
    position_error_m: float
    """||shift of the initial position|| (Eq. 5.9, after the velocity shift of Eq. 5.8)."""
    velocity_error_mps: float
    """||terminal velocity|| of the heuristic's flight = ||shift of the initial velocity||."""
    transitions: dict[str, np.ndarray]
    terminal: dict[str, float]
    heuristic_actions: NDArray[np.int64]
    """The heuristic's own action sequence (step (a)), before any cut."""
    min_glideslope_before_last_deg: float
    """Minimum glideslope of the stored rollout without the last state before touchdown."""


def _record(
    env: PoweredDescentEnv, actions: list[int], r0: Array, v0: Array, mass: float
) -> tuple[dict[str, list[object]], dict[str, Any]]:
    """Fly ``actions`` in the env from (r0, v0), storing transitions and the positions
    (initial one included); the last action is repeated if the episode outlasts the
    sequence."""
    obs, _ = env.reset(
        seed=0, options={"initial_state": {"position": r0, "velocity": v0, "mass": mass}}
    )
    rows: dict[str, list[object]] = {
        k: [] for k in ("obs", "action", "reward", "next_obs", "terminated")
    }
    rows["position"] = [np.asarray(r0, dtype=np.float64).copy()]
    k = 0
    while True:
        a = actions[min(k, len(actions) - 1)]
        nxt, reward, terminated, truncated, info = env.step(a)
        for key, value in zip(
            rows, (obs, a, reward, nxt, terminated, info["position"]), strict=True
        ):
            rows[key].append(value)
        obs, k = nxt, k + 1
        if terminated or truncated:
            return rows, info


def make_demonstration(
    position: Array,
    velocity: Array,
    env_config: EnvConfig,
    guidance: GuidanceConfig,
    mass: float = MASS0_KG,
) -> DemoRecord | Trajectory:
    """One demonstration, or the failed Trajectory when the optimiser finds no solution."""
    traj = solve_min_fuel(position, velocity, mass, guidance)
    if not traj.ok:
        return traj
    env = PoweredDescentEnv(config=env_config)
    table = env.actions.thrust_n
    # (a) the heuristic, closed loop, from the optimal initial state
    actions, r_end, v_end = heuristic_flight(traj, position, velocity, mass, env_config, guidance)
    v_err = v_end.copy()
    heuristic_position_err = float(np.linalg.norm(r_end))
    heuristic = np.asarray(actions, dtype=np.int64)
    # (b) hindsight, Eq. 5.8 then 5.9, with the action sequence held fixed, and (c) the
    # stored rollout in the env from the adjusted state. A velocity shift can make the
    # shifted flight dip below r_z = 0 before its last action; the env then terminates it
    # early, so the sequence is cut there and the shifts recomputed (a few rounds).
    for _ in range(8):
        _, v_end = _fly(
            actions,
            np.asarray(position, float),
            np.asarray(velocity, float),
            mass,
            env_config,
            table,
        )
        v0_adj = np.asarray(velocity) - v_end
        r_err, _ = _fly(actions, np.asarray(position, float), v0_adj, mass, env_config, table)
        # Lowered by 1 um so the shifted flight ends just below r_z = 0 on its last action.
        r0_adj = np.asarray(position) - r_err - np.array([0.0, 0.0, 1e-6])
        rows, info = _record(env, actions, r0_adj, v0_adj, mass)
        if len(rows["action"]) >= len(actions):
            break
        actions = actions[: len(rows["action"])]
    positions = np.asarray(rows.pop("position"))
    transitions = {key: np.asarray(value) for key, value in rows.items()}
    # States t = 0 .. T-1 (the final one, at or below the ground, excluded as in the env),
    # and the same without the last one before touchdown, which the r = 0 pin puts a few
    # cm above the target, so that its glideslope depends on the last action alone.
    glideslopes = glideslope_deg(positions[:-1])
    return DemoRecord(
        np.asarray(position, float),
        np.asarray(velocity, float),
        traj,
        heuristic_position_err,
        r0_adj,
        v0_adj,
        float(np.linalg.norm(r_err)),
        float(np.linalg.norm(v_err)),
        transitions,
        info["terminal"],
        heuristic,
        float(glideslopes[:-1].min()) if len(glideslopes) > 1 else math.nan,
    )


def make_demonstrations(
    observation: str = "shaped",
    guidance: GuidanceConfig | None = None,
    env_config: EnvConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
    initial_conditions: Sequence[int] | None = None,
) -> tuple[Demonstrations, pd.DataFrame, list[DemoRecord | Trajectory]]:
    """The 33 demonstrations (or those of ``initial_conditions``, indices into
    :func:`demo_initial_conditions`); returns the transitions, a per-IC statistics frame,
    records."""
    env_config = env_config or make_config("demonstrations", observation=observation)
    guidance = guidance or GuidanceConfig(
        gs_lim_deg=env_config.gs_lim_deg, tz_max_n=env_config.tz_max_n
    )
    records: list[DemoRecord | Trajectory] = []
    stats = []
    every = demo_initial_conditions()
    chosen = range(len(every)) if initial_conditions is None else initial_conditions
    ics = [every[i] for i in chosen]
    for done, (i, (r0, v0)) in enumerate(zip(chosen, ics, strict=True), 1):
        rec = make_demonstration(r0, v0, env_config, guidance)
        records.append(rec)
        if isinstance(rec, DemoRecord):
            traj = rec.trajectory
            _, _, fuel_rolled = rollout_continuous(traj, env_config)
            stats.append(
                {
                    "ic": i,
                    "status": traj.status,
                    "t_f_s": traj.t_f,
                    "fuel_optimiser_kg": traj.fuel_kg,
                    "fuel_rolled_out_kg": fuel_rolled,
                    "min_glideslope_opt_deg": float(glideslope_deg(traj.position[:-1]).min()),
                    "position_error_m": rec.position_error_m,
                    "heuristic_position_error_m": rec.heuristic_position_error_m,
                    "velocity_error_mps": rec.velocity_error_mps,
                    "fuel_discrete_kg": rec.terminal["fuel_kg"],
                    "min_glideslope_discrete_deg": rec.terminal["min_glideslope_deg"],
                    "min_glideslope_before_last_deg": rec.min_glideslope_before_last_deg,
                    "heuristic_steps": len(rec.heuristic_actions),
                    "stored_steps": len(rec.transitions["action"]),
                    "success": rec.terminal["success"],
                    "final_position_m": rec.terminal[XY_POSITION],
                    "final_speed_mps": math.hypot(
                        rec.terminal["xy_velocity_mps"], rec.terminal["z_velocity_mps"]
                    ),
                }
            )
        else:
            stats.append({"ic": i, "status": rec.status, "message": rec.message})
        if progress is not None:
            progress(done, len(ics))
    ok = [r for r in records if isinstance(r, DemoRecord)]
    if not ok:
        # Every one failed: the settings, not one hard initial state, are the cause (e.g. a
        # t_f slack that pushes the time of flight past what the lander's fuel allows).
        statuses = sorted({str(s.get("status")) for s in stats})
        raise ValueError(
            f"no demonstration could be computed: all {len(ics)} optimisations failed "
            f"(status {', '.join(statuses)}) with t_f_slack_s = {guidance.t_f_slack_s:g} s, "
            f"n_nodes = {guidance.n_nodes}, tz_constraint = {guidance.tz_constraint!r}; "
            "allowed: settings under which the optimiser finds a trajectory (the defaults do)"
        )
    cat = {k: np.concatenate([r.transitions[k] for r in ok]) for k in ok[0].transitions}
    demos = Demonstrations(
        obs=cat["obs"].astype(np.float32),
        action=cat["action"].astype(np.int64),
        reward=cat["reward"].astype(np.float64),
        next_obs=cat["next_obs"].astype(np.float32),
        terminated=cat["terminated"].astype(np.bool_),
        metadata=metadata_for(env_config),
    )
    return demos, pd.DataFrame(stats), records


def statistics_tables(
    stats: pd.DataFrame, guidance: GuidanceConfig | None = None, gs_lim_deg: float = 30.0
) -> str:
    """Markdown: continuous-trajectory fuel and glideslope, and thesis Table 5.2.

    ``guidance`` (optional) names the hindsight horizon and t_f slack in the heading;
    ``gs_lim_deg`` is the limit the glideslope counts use.
    """
    ok = stats[stats["status"] == "optimal"]

    def row(name: str, col: str) -> str:
        x = ok[col].astype(float)
        return f"| {name} | {x.mean():.2f} | {x.min():.2f} | {x.max():.2f} | {x.std(ddof=0):.2f} |"

    head = "| | mean | min | max | std |\n|---|---|---|---|---|"
    settings = (
        ""
        if guidance is None
        else f" (heuristic flown to {guidance.hindsight_horizon}, "
        f"t_f slack {guidance.t_f_slack_s:g} s)"
    )
    below = int((ok["min_glideslope_discrete_deg"] < gs_lim_deg).sum())
    below_before_last = int((ok["min_glideslope_before_last_deg"] < gs_lim_deg).sum())
    parts = [
        f"Optimal trajectories ({len(ok)} of {len(stats)} solved; thesis §5.4.1: mean fuel "
        "340.1 kg with the Tz_max constraint, 241 kg without):\n",
        head,
        row("fuel, optimiser (kg)", "fuel_optimiser_kg"),
        row("fuel, thrust rolled out (kg)", "fuel_rolled_out_kg"),
        row("time of flight (s)", "t_f_s"),
        row("min glideslope (deg)", "min_glideslope_opt_deg"),
        "",
        f"Discretised trajectories{settings} (thesis Table 5.2: position error 68.22 / 28.03 "
        "/ 154.82 / 35.2 m, velocity error 4.86 / 3.41 / 7.06 / 1.1 m/s, fuel 286 / 240.3 / "
        "335.8 / 27.1 kg):\n",
        head,
        row("position error: initial-position shift (m)", "position_error_m"),
        row("position error: heuristic flight's end (m)", "heuristic_position_error_m"),
        row("velocity error (m/s)", "velocity_error_mps"),
        row("fuel (kg)", "fuel_discrete_kg"),
        row("min glideslope (deg)", "min_glideslope_discrete_deg"),
        row("min glideslope, without the last state (deg)", "min_glideslope_before_last_deg"),
        row("heuristic steps", "heuristic_steps"),
        "",
        f"successful landings after hindsight adjustment: {int(ok['success'].sum())} of "
        f"{len(ok)}; glideslope below {gs_lim_deg:g} deg: {below} of {len(ok)} "
        f"({below_before_last} without the last state before touchdown; thesis §5.4.2: 6)",
    ]
    return "\n".join(parts)


__all__ = [
    "DemoRecord",
    "demo_initial_conditions",
    "heuristic_action",
    "heuristic_flight",
    "make_demonstration",
    "make_demonstrations",
    "rollout_continuous",
    "statistics_tables",
]
