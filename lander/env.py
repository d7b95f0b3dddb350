"""The Gymnasium environment ``lander/PoweredDescent-v0`` and its continuous twin."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from lander.actions import ActionSet, check_continuous, check_discrete, continuous_to_thrust
from lander.config import EnvConfig, make_config
from lander.core import TERMINAL_KEYS, DescentBatch


def resolve_config(
    config: EnvConfig | None, scenario: str | None, overrides: dict[str, Any]
) -> EnvConfig:
    """One place for the env constructors: a config, or a scenario plus overrides."""
    if config is not None:
        if scenario is not None and scenario != "nominal":
            raise ValueError("pass either config= or scenario=, not both")
        return config.replace(**overrides) if overrides else config
    return make_config(scenario or "nominal", **overrides)


class PoweredDescentEnv(gym.Env[NDArray[np.float32], Any]):
    """3-DOF Mars powered descent (Wilson 2025, §4.2; Gaudet et al. 2020).

    ## Description
    A lander starts 2.3-2.4 km above the surface moving at up to 100 m/s and must reach the
    target at the origin softly, using as little fuel as possible. Translational dynamics
    only: r' = v, v' = (F_T + F_D) / m + g, m' = -||F_T|| / (Isp g_ref), integrated with RK4
    (4 x 0.05 s substeps per 0.2 s control step, thrust held over the step).

    ## Action Space
    ``lander/PoweredDescent-v0``: ``Discrete(n_x * n_y * n_z)`` (27 by default). Action
    ``i_x * n_y * n_z + i_y * n_z + i_z`` commands T_x, T_y from
    ``linspace(-tmax_xy_n, tmax_xy_n, n)`` and T_z from ``{0, tz_mid_n, tz_max_n}``.
    ``lander/PoweredDescentContinuous-v0``: ``Box(-1, 1, (3,))`` mapped linearly to
    T_x, T_y in [-tmax_xy_n, tmax_xy_n] and T_z in [0, tz_max_n]; actions outside [-1, 1]
    are clipped. Non-integer, out-of-range or non-finite actions raise ``ActionError``.

    ## Observation Space
    ``observation="shaped"`` (default, Eq. 4.12): ``[v - v_targ (3), t_go, r_z]``;
    ``observation="raw"`` (Eq. 4.13): ``[r, v, m] * raw_scale``. float32, unbounded.

    ## Rewards
    Eq. 4.4 on the state after each step: ``alpha ||v - v_targ|| + beta ||F_T|| / F_T^max +
    eta`` plus ``kappa`` on a successful landing (r_z < 0, ||r|| < r_lim, ||v|| < v_lim and
    the minimum glideslope over the trajectory >= gs_lim). Every coefficient is a field of
    :class:`~lander.config.EnvConfig`.

    ## Starting State
    Uniform over Table 4.1 (``init_distribution="uniform"``) or normal around Table 6.6
    (``"normal"``, the ``changed`` scenario); or exactly
    ``reset(options={"initial_state": {"position": r, "velocity": v, "mass": m}})``.

    ## Episode Termination
    Terminated when r_z <= 0 or, with ``handover_altitude_m = h``, when r_z <= h (hand-over
    to a terminal-descent controller). Truncated after ``max_steps`` (500) steps. The final
    step's ``info["terminal"]`` holds xy-position, xy-velocity, z-velocity, fuel, landed,
    success, minimum glideslope and the episode's return and length.

    ## Arguments
    ``scenario`` (``nominal`` | ``demonstrations`` | ``disturbed`` | ``changed``), any
    :class:`~lander.config.EnvConfig` field as a keyword (``observation="raw"``,
    ``tmax_xy_n=11_000.0``, ...), or ``config=EnvConfig(...)``; ``render_mode="rgb_array"``.
    Every step's ``info`` has ``position``, ``velocity``, ``mass``, ``thrust`` and
    ``disturbance`` (the force applied over that step).

    ## Version History
    - v0: initial release (docs/environment.md).
      ``target_velocity_profile="polynomial"`` (Appendix A,
      Eq. A.1 with ``target_velocity_coeffs``, Table A.1 by default) replaces the v_targ
      of Eq. 4.6 in the reward and the shaped observation; the default ``"heuristic"``
      leaves v0's dynamics, reward and observations unchanged.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        config: EnvConfig | None = None,
        scenario: str | None = None,
        continuous: bool = False,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        self.config = resolve_config(config, scenario, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}; allowed: None, 'rgb_array'")
        self.render_mode = render_mode
        self.continuous = continuous
        self.actions = ActionSet.from_config(self.config)
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(self.config.obs_dim,), dtype=np.float32
        )
        self.action_space: gym.spaces.Space[Any]
        if continuous:
            self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        else:
            self.action_space = gym.spaces.Discrete(self.actions.n)
        self._sim = DescentBatch(self.config, 1)
        self._done = True
        self._trajectory: list[NDArray[np.float64]] = []

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        initial = (options or {}).get("initial_state")
        self._sim.reset_rows([0], [self.np_random], [initial])
        self._done = False
        self._trajectory = [self._sim.position[0].copy()]
        info = {k: v[0] for k, v in self._sim.state_info().items()}
        return self._sim.observe()[0], info

    def thrust_of(self, action: Any) -> NDArray[np.float64]:
        """The (1, 3) thrust in newtons that ``action`` commands (validated)."""
        if self.continuous:
            return continuous_to_thrust(check_continuous(action), self.config)
        return self.actions.thrust_n[check_discrete(action, self.actions.n)]

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("the episode has ended (or never began): call reset() first")
        thrust = self.thrust_of(action)
        out = self._sim.step(thrust)
        terminated, truncated = bool(out.terminated[0]), bool(out.truncated[0])
        sim = self._sim
        info: dict[str, Any] = {
            "position": sim.position[0].copy(),
            "velocity": sim.velocity[0].copy(),
            "mass": sim.mass[0].copy(),
            "thrust": thrust[0],
            "disturbance": out.disturbance[0].copy(),
        }
        self._trajectory.append(info["position"])
        if terminated or truncated:
            self._done = True
            stats = self._sim.terminal_stats(out)
            info["terminal"] = {k: stats[k][0].item() for k in TERMINAL_KEYS}
        return out.obs[0], float(out.reward[0]), terminated, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array":
            return None
        from lander.render import render_trajectory

        return render_trajectory(np.asarray(self._trajectory), self.config)


__all__ = ["PoweredDescentEnv", "resolve_config"]
