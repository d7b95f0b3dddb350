"""Random-policy rollouts in the vectorised environment (a baseline and a smoke check)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lander.core import TERMINAL_KEYS
from lander.vector import PoweredDescentVectorEnv


def random_rollout(
    n_episodes: int, scenario: str = "nominal", seed: int = 0, num_envs: int = 64, **overrides: Any
) -> pd.DataFrame:
    """Terminal statistics of ``n_episodes`` episodes flown with uniformly random actions.

    Env ``i`` is seeded with ``seed + i`` and the action stream with ``seed``; the first
    ``n_episodes`` episodes to finish are kept, in the order they finish.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes = {n_episodes}; allowed: an integer >= 1")
    env = PoweredDescentVectorEnv(min(num_envs, n_episodes), scenario=scenario, **overrides)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    rows: list[dict[str, Any]] = []
    while len(rows) < n_episodes:
        actions = rng.integers(env.actions.n, size=env.num_envs)
        _, _, _, _, info = env.step(actions)
        for i in np.flatnonzero(info["_terminal"]):
            rows.append({k: info["terminal"][k][i].item() for k in TERMINAL_KEYS})
    return pd.DataFrame(rows[:n_episodes])


__all__ = ["random_rollout"]
