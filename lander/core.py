"""The batched episode simulator shared by the single and the vectorised environment.

:class:`DescentBatch` holds B independent episodes as arrays and advances them together
with the pure functions of :mod:`lander.dynamics` and :mod:`lander.reward`. Each row owns
its own ``numpy.random.Generator`` (initial state and disturbance draws), so a row's numbers
depend only on its own seed, never on the other rows. The single environment is a batch of
one, which is what makes vector-vs-single equality hold bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lander.config import EnvConfig
from lander.dynamics import sample_disturbance, sample_initial_state, step_dynamics
from lander.reward import (
    above_floor,
    glideslope_deg,
    norm3,
    norm_xy,
    observe,
    shaped_reward,
    success_condition,
    target_velocity,
)
from lander.vocabulary import (
    FUEL,
    GLIDESLOPE_OK,
    SUCCESS,
    TERMINAL_METRICS,
    XY_POSITION,
    XY_VELOCITY,
    Z_POSITION,
    Z_VELOCITY,
)

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Keys of the per-episode terminal statistics (docs/environment.md), in table order.
TERMINAL_KEYS = (
    *TERMINAL_METRICS,
    Z_POSITION,
    "landed",
    SUCCESS,
    "min_glideslope_deg",
    "glideslope_ok",
    "min_glideslope_all_deg",
    "glideslope_ok_all",
    "truncated",
    "episode_return",
    "episode_steps",
)


@dataclass
class StepOutput:
    """What one batched step produces, before any autoreset."""

    obs: NDArray[np.float32]
    reward: Array
    terminated: BoolArray
    truncated: BoolArray
    success: BoolArray
    thrust: Array
    disturbance: Array


class DescentBatch:
    """B powered-descent episodes advanced in lockstep."""

    def __init__(self, config: EnvConfig, batch: int) -> None:
        self.config = config
        self.batch = batch
        c = config
        self._gravity = np.asarray(c.gravity_mps2, dtype=np.float64)
        self.position = np.zeros((batch, 3))
        self.velocity = np.zeros((batch, 3))
        self.mass = np.zeros(batch)
        self.mass0 = np.zeros(batch)
        self.v0_norm = np.zeros(batch)
        self.steps = np.zeros(batch, dtype=np.int64)
        self.min_glideslope = np.zeros(batch)
        """Eq. 4.5 over the states at or above ``gs_floor_m`` (the success test's)."""
        self.min_glideslope_all = np.zeros(batch)
        """Eq. 4.5 over every state t < T (as written), recorded beside it."""
        self.episode_return = np.zeros(batch)
        self.disturbance = np.zeros((batch, c.max_steps, 3))
        self.rngs: list[np.random.Generator | None] = [None] * batch
        self._rows = np.arange(batch)
        self._no_disturbance = np.zeros((batch, 3))
        self._no_disturbance.setflags(write=False)
        self._no_success = np.zeros(batch, dtype=np.bool_)
        self._no_success.setflags(write=False)

    # ------------------------------------------------------------------ reset

    def reset_rows(
        self,
        rows: Sequence[int],
        rngs: Sequence[np.random.Generator],
        initial_states: Sequence[Mapping[str, Any] | None] | None = None,
    ) -> None:
        """Start new episodes in ``rows``, drawing from each row's own generator.

        Args:
            rows: row indices.
            rngs: one generator per row (kept for the row's later resets).
            initial_states: optional per-row ``{"position", "velocity", "mass"}``; the
                initial state is then not drawn, but the disturbance still is.
        """
        c = self.config
        for j, row in enumerate(rows):
            rng = rngs[j]
            self.rngs[row] = rng
            given = initial_states[j] if initial_states is not None else None
            if given is None:
                r0, v0, m0 = sample_initial_state(rng, c)
            else:
                r0, v0, m0 = parse_initial_state(given)
            self.position[row] = r0
            self.velocity[row] = v0
            self.mass[row] = m0
            self.mass0[row] = m0
            self.disturbance[row] = sample_disturbance(rng, c)
        rows_arr = np.asarray(rows, dtype=np.int64)
        self.v0_norm[rows_arr] = np.sqrt(np.sum(self.velocity[rows_arr] ** 2, axis=1))
        self.steps[rows_arr] = 0
        self.episode_return[rows_arr] = 0.0
        start = self.position[rows_arr]
        angle = glideslope_deg(start)
        self.min_glideslope[rows_arr] = above_floor(angle, start, c.gs_floor_m)
        self.min_glideslope_all[rows_arr] = angle

    def observe(self) -> NDArray[np.float32]:
        v_targ, t_go = target_velocity(self.position, self.velocity, self.v0_norm, self.config)
        return observe(self.position, self.velocity, self.mass, v_targ, t_go, self.config)

    # ------------------------------------------------------------------- step

    def step(self, thrust: Array) -> StepOutput:
        """Advance every row by one control step with the given (B, 3) thrust."""
        c = self.config
        if c.disturbed:
            disturbance = self.disturbance[self._rows, self.steps]
        else:
            disturbance = self._no_disturbance
        thrust_norm = norm3(thrust)
        self.position, self.velocity, self.mass = step_dynamics(
            self.position,
            self.velocity,
            self.mass,
            thrust,
            disturbance,
            self._gravity,
            c.alpha_t,
            c.dt_s,
            c.substeps,
            thrust_norm,
        )
        self.steps += 1
        rz = self.position[:, 2]
        below = rz <= (0.0 if c.handover_altitude_m is None else max(c.handover_altitude_m, 0.0))
        terminated = below
        truncated = self.steps >= c.max_steps
        if below.any():
            truncated &= ~terminated
            # The success test needs r_z < 0, so it only runs once some row is down.
            success = success_condition(self.position, self.velocity, self.min_glideslope, c)
        else:
            success = self._no_success
        v_targ, t_go = target_velocity(self.position, self.velocity, self.v0_norm, c)
        reward = shaped_reward(self.velocity, v_targ, thrust_norm, success, c)
        self.episode_return += reward
        # Eq. 4.5 ranges over t = 0 .. T-1: the final state of an episode is excluded.
        done = terminated | truncated
        angle = glideslope_deg(self.position)
        floored = above_floor(angle, self.position, c.gs_floor_m)
        glideslope = np.minimum(self.min_glideslope, floored)
        every = np.minimum(self.min_glideslope_all, angle)
        if done.any():
            glideslope = np.where(done, self.min_glideslope, glideslope)
            every = np.where(done, self.min_glideslope_all, every)
        self.min_glideslope, self.min_glideslope_all = glideslope, every
        obs = observe(self.position, self.velocity, self.mass, v_targ, t_go, c)
        return StepOutput(obs, reward, terminated, truncated, success, thrust, disturbance)

    # -------------------------------------------------------------- statistics

    def terminal_stats(self, out: StepOutput) -> dict[str, NDArray[Any]]:
        """Terminal statistics of every row's current state (meaningful where done)."""
        c = self.config
        landed = self.position[:, 2] <= 0.0
        return {
            XY_POSITION: norm_xy(self.position),
            XY_VELOCITY: norm_xy(self.velocity),
            Z_VELOCITY: np.abs(self.velocity[:, 2]),
            FUEL: self.mass0 - self.mass,
            Z_POSITION: self.position[:, 2].copy(),
            "landed": landed,
            SUCCESS: out.success.copy(),
            "min_glideslope_deg": self.min_glideslope.copy(),
            GLIDESLOPE_OK: self.min_glideslope >= c.gs_lim_deg,
            "min_glideslope_all_deg": self.min_glideslope_all.copy(),
            "glideslope_ok_all": self.min_glideslope_all >= c.gs_lim_deg,
            "truncated": out.truncated.copy(),
            "episode_return": self.episode_return.copy(),
            "episode_steps": self.steps.copy(),
        }

    def state_info(self) -> dict[str, Array]:
        return {
            "position": self.position.copy(),
            "velocity": self.velocity.copy(),
            "mass": self.mass.copy(),
        }


def parse_initial_state(state: Mapping[str, Any]) -> tuple[Array, Array, float]:
    """Validate ``{"position": r, "velocity": v, "mass": m}`` from reset options."""
    missing = {"position", "velocity", "mass"} - set(state)
    if missing:
        raise ValueError(
            f"options['initial_state'] is missing {sorted(missing)}; "
            "expected keys 'position' (3,), 'velocity' (3,), 'mass' (scalar)"
        )
    r = np.asarray(state["position"], dtype=np.float64)
    v = np.asarray(state["velocity"], dtype=np.float64)
    m = float(np.asarray(state["mass"], dtype=np.float64))
    for name, x in (("position", r), ("velocity", v)):
        if x.shape != (3,) or not np.all(np.isfinite(x)):
            raise ValueError(
                f"options['initial_state']['{name}'] must be 3 finite numbers, got {x.tolist()}"
            )
    if not np.isfinite(m) or m <= 0:
        raise ValueError(f"options['initial_state']['mass'] must be a finite mass > 0, got {m}")
    return r.copy(), v.copy(), m
