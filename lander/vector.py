"""A numpy-vectorised powered-descent environment with the single env's semantics.

Autoreset convention (same step): when an episode ends in :meth:`step`, the returned
``obs`` row already belongs to the next episode, while everything about the step that ended
it stays available in ``info``:

- ``info["final_obs"]``: (B, obs_dim), the observation each env reached with this step
  (identical to ``obs`` for the envs that did not finish); ``info["_final_obs"]`` marks the
  finished ones. A replay memory stores ``(obs_t, a_t, r_t, info["final_obs"], terminated)``
  and so never links two episodes.
- ``info["terminal"]``: a dict of (B,) arrays of terminal statistics, valid where
  ``info["_terminal"]`` is true.
- ``info["position"]``, ``"velocity"``, ``"mass"``, ``"thrust"``, ``"disturbance"``: the
  state reached and the forces applied in this step, before any reset.

Env ``i`` owns its random generator: seeded with ``seeds[i]``, it produces exactly the
episodes of ``PoweredDescentEnv`` reset with ``seed=seeds[i]`` and then reset without a seed
after each episode, bit for bit (tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import NDArray

from lander.actions import ActionSet, check_continuous, check_discrete, continuous_to_thrust
from lander.config import EnvConfig
from lander.core import TERMINAL_KEYS, DescentBatch
from lander.env import resolve_config
from lander.reward import observe, target_velocity


class PoweredDescentVectorEnv(VectorEnv[NDArray[np.float32], Any, Any]):
    """B powered-descent environments stepped as one numpy program (see module docstring).

    Args:
        num_envs: batch size B.
        config, scenario, **overrides: as for :class:`~lander.env.PoweredDescentEnv`.
        continuous: continuous thrust actions instead of the discrete table.
        autoreset: reset finished envs inside :meth:`step` (default). With ``False`` a
            finished env must be reset with ``reset(options={"reset_mask": mask})`` before
            it is stepped again.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        config: EnvConfig | None = None,
        scenario: str | None = None,
        continuous: bool = False,
        autoreset: bool = True,
        **overrides: Any,
    ) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} is invalid; allowed: an integer >= 1")
        self.config = resolve_config(config, scenario, overrides)
        self.num_envs = num_envs
        self.continuous = continuous
        self.autoreset = autoreset
        if not autoreset:
            self.metadata = {"autoreset_mode": AutoresetMode.DISABLED}
        self.actions = ActionSet.from_config(self.config)
        self.single_observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(self.config.obs_dim,), dtype=np.float32
        )
        self.single_action_space: gym.spaces.Space[Any]
        if continuous:
            self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        else:
            self.single_action_space = gym.spaces.Discrete(self.actions.n)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.sim = DescentBatch(self.config, num_envs)
        self._obs = np.zeros((num_envs, self.config.obs_dim), dtype=np.float32)
        self._done = np.ones(num_envs, dtype=np.bool_)
        self._rngs: list[np.random.Generator | None] = [None] * num_envs

    # ------------------------------------------------------------------ reset

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset all envs, or those of ``options["reset_mask"]``.

        Args:
            seed: an int (env i gets ``seed + i``), one seed per env, or None (keep each
                env's generator; fresh entropy for an env never seeded).
            options: ``reset_mask`` (B,) bool; ``initial_state`` with ``position`` and
                ``velocity`` of shape (3,) or (B, 3) and ``mass`` scalar or (B,).
        """
        options = options or {}
        mask = np.asarray(options.get("reset_mask", np.ones(self.num_envs, dtype=np.bool_)))
        if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({self.num_envs},), "
                f"got {mask.dtype} {mask.shape}"
            )
        seeds = self._seed_list(seed)
        rows = np.flatnonzero(mask).tolist()
        for i in rows:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        states = self._initial_states(options.get("initial_state"), rows)
        self.sim.reset_rows(rows, [self._rngs[i] for i in rows], states)  # type: ignore[misc]
        self._obs[rows] = self._observe_rows(rows)
        self._done[rows] = False
        return self._obs.copy(), self.sim.state_info()

    def _seed_list(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} envs")
        return [None if s is None else int(s) for s in seeds]

    def _initial_states(self, given: Any, rows: list[int]) -> list[dict[str, Any]] | None:
        if given is None:
            return None
        b = self.num_envs
        pos = np.broadcast_to(np.asarray(given["position"], dtype=np.float64), (b, 3))
        vel = np.broadcast_to(np.asarray(given["velocity"], dtype=np.float64), (b, 3))
        mass = np.broadcast_to(np.asarray(given["mass"], dtype=np.float64), (b,))
        return [{"position": pos[i], "velocity": vel[i], "mass": mass[i]} for i in rows]

    def _observe_rows(self, rows: list[int]) -> NDArray[np.float32]:
        s = self.sim
        r, v, m = s.position[rows], s.velocity[rows], s.mass[rows]
        v_targ, t_go = target_velocity(r, v, s.v0_norm[rows], self.config)
        return observe(r, v, m, v_targ, t_go, self.config)

    # ------------------------------------------------------------------- step

    def thrust_of(self, actions: Any) -> NDArray[np.float64]:
        """The (B, 3) thrust in newtons that a batch of actions commands (validated)."""
        if self.continuous:
            return continuous_to_thrust(check_continuous(actions, self.num_envs), self.config)
        return self.actions.thrust_n[check_discrete(actions, self.actions.n, self.num_envs)]

    def step(
        self, actions: Any
    ) -> tuple[
        NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict
    ]:
        if self._done.any():
            raise RuntimeError(
                f"envs {np.flatnonzero(self._done).tolist()} have no running episode: "
                "call reset() (with options={'reset_mask': ...}) first"
            )
        thrust = self.thrust_of(actions)
        out = self.sim.step(thrust)
        done = out.terminated | out.truncated
        info: dict[str, Any] = self.sim.state_info()
        info["thrust"] = thrust
        info["disturbance"] = out.disturbance.copy()
        info["final_obs"] = out.obs
        info["_final_obs"] = done
        info["terminal"] = {}
        info["_terminal"] = done
        if done.any():
            stats = self.sim.terminal_stats(out)
            info["terminal"] = {k: stats[k] for k in TERMINAL_KEYS}
        obs = out.obs.copy()
        if done.any() and self.autoreset:
            rows = np.flatnonzero(done).tolist()
            self.sim.reset_rows(rows, [self._rngs[i] for i in rows])  # type: ignore[misc]
            obs[rows] = self._observe_rows(rows)
        elif done.any():
            self._done |= done
        self._obs = obs
        return obs, out.reward, out.terminated, out.truncated, info

    # ------------------------------------------------------------- checkpoints

    _SIM_ARRAYS = (
        "position",
        "velocity",
        "mass",
        "mass0",
        "v0_norm",
        "steps",
        "min_glideslope",
        "min_glideslope_all",
        "episode_return",
        "disturbance",
    )

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue bit for bit: arrays and every env's RNG state."""
        state: dict[str, Any] = {k: getattr(self.sim, k).copy() for k in self._SIM_ARRAYS}
        state["obs"] = self._obs.copy()
        state["done"] = self._done.copy()
        state["rng_states"] = [None if g is None else g.bit_generator.state for g in self._rngs]
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot taken from an env of the same shape."""
        # A snapshot from before the glideslope's floor holds the literal minimum only.
        state = {"min_glideslope_all": state["min_glideslope"], **state}
        for k in self._SIM_ARRAYS:
            getattr(self.sim, k)[...] = np.asarray(state[k])
        self._obs[...] = np.asarray(state["obs"])
        self._done[...] = np.asarray(state["done"])
        for i, rng_state in enumerate(state["rng_states"]):
            if rng_state is None:
                self._rngs[i] = None
            else:
                gen, _ = seeding.np_random(0)
                gen.bit_generator.state = rng_state
                self._rngs[i] = gen
            self.sim.rngs[i] = self._rngs[i]


def make_vector_env(
    num_envs: int, scenario: str = "nominal", continuous: bool = False, **overrides: Any
) -> PoweredDescentVectorEnv:
    """A vectorised environment of a named scenario, any config field overridden."""
    return PoweredDescentVectorEnv(num_envs, scenario=scenario, continuous=continuous, **overrides)


__all__ = ["PoweredDescentVectorEnv", "make_vector_env"]
