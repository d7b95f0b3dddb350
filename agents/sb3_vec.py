"""Our numpy vector env behind SB3's ``VecEnv`` interface (an alternative to DummyVecEnv)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from lander.config import EnvConfig
from lander.core import TERMINAL_KEYS
from lander.vector import PoweredDescentVectorEnv


class LanderVecEnv(VecEnv):
    """B environments stepped as one numpy program, in SB3's conventions.

    A finished env's ``infos[i]`` carries ``terminal_observation``, ``TimeLimit.truncated``
    and our ``terminal`` statistics, exactly as SB3's DummyVecEnv over single envs would.
    """

    def __init__(self, config: EnvConfig, seeds: Sequence[int], continuous: bool = True):
        self.venv = PoweredDescentVectorEnv(len(seeds), config=config, continuous=continuous)
        super().__init__(
            len(seeds), self.venv.single_observation_space, self.venv.single_action_space
        )
        # SB3's convention: seeds for the next reset only; ``seed(s)`` (which SB3's models
        # call with their own seed) replaces them, and a reset uses them up.
        self._seeds = [int(s) for s in seeds]
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        obs, _ = self.venv.reset(seed=list(self._seeds))
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones).tolist():
            infos[i] = {
                "terminal_observation": info["final_obs"][i],
                "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                "terminal": {k: info["terminal"][k][i].item() for k in TERMINAL_KEYS},
            }
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute of the vector env. Its B envs are one program and share their
        attributes, so ``indices`` must name all of them (or be None)."""
        self._all(self._indices(indices), "set_attr")
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any
    ) -> list[Any]:
        """Call a method of the vector env once for all its envs (they are one program,
        so ``indices`` must name all of them, or be None); its result, once per index."""
        chosen = self._indices(indices)
        self._all(chosen, "env_method")
        return [getattr(self.venv, method_name)(*args, **kwargs)] * len(chosen)

    def _all(self, chosen: list[int], what: str) -> None:
        if sorted(chosen) != list(range(self.num_envs)):
            raise ValueError(
                f"{what}: indices={chosen} names some of the {self.num_envs} envs; allowed: "
                "None or all of them (LanderVecEnv's envs are one program and share their "
                "attributes; use DummyVecEnv for envs of their own)"
            )

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)


__all__ = ["LanderVecEnv"]
