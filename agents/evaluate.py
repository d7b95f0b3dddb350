"""Greedy test episodes in the vectorised environment and their terminal-state tables."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
import torch

from agents.qnet import Params, forward, select
from lander.config import EnvConfig, make_config
from lander.core import TERMINAL_KEYS
from lander.stats import terminal_table
from lander.vector import PoweredDescentVectorEnv

Policy = Callable[[np.ndarray], np.ndarray]


def episode_seed(seed: int, episode: int) -> int:
    """The environment seed of test episode ``episode`` (independent of the batch size)."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


def greedy_policy(params: Params, seed_index: int = 0) -> Policy:
    """argmax_a Q(s, a) of one network of a batched set."""
    net = select(params, [seed_index])

    def policy(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            q = forward(net, torch.from_numpy(np.ascontiguousarray(obs))[None])
        return q[0].argmax(dim=1).numpy()

    return policy


def evaluate(
    policy: Policy,
    n_episodes: int,
    scenario: str = "nominal",
    seed: int = 0,
    config: EnvConfig | None = None,
    num_envs: int = 256,
    terminal_descent: bool = False,
    continuous: bool = False,
    **overrides: Any,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run ``n_episodes`` greedy test episodes (no learning) and tabulate them.

    Episode j starts from the environment seeded with :func:`episode_seed` (seed, j), so the
    episodes, and the table, do not depend on ``num_envs``. With ``terminal_descent`` (the
    config needs ``handover_altitude_m``), episodes that reach the hand-over altitude are
    finished by the optimiser (§6.3.3) and their terminal statistics are those of the
    landing, the fuel including both phases.

    Returns:
        (terminal table in thesis Table 4.4 format, per-episode terminal states).
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes = {n_episodes}; allowed: an integer >= 1")
    env_config = config if config is not None else make_config(scenario, **overrides)
    if terminal_descent and env_config.handover_altitude_m is None:
        raise ValueError("terminal_descent needs an env with handover_altitude_m (e.g. 10.0)")
    b = min(num_envs, n_episodes)
    env = PoweredDescentVectorEnv(b, config=env_config, continuous=continuous, autoreset=False)
    episode_of_row = list(range(b))
    obs, _ = env.reset(seed=[episode_seed(seed, j) for j in episode_of_row])
    running = np.ones(b, dtype=np.bool_)
    next_episode = b
    rows: list[dict[str, Any]] = []
    while running.any():
        chosen = np.asarray(policy(obs))
        fill = 0.0 if continuous else 0  # rows out of episodes: any valid action
        actions = np.where(running.reshape((-1,) + (1,) * (chosen.ndim - 1)), chosen, fill)
        obs, _, _, _, info = env.step(actions)
        finished = np.flatnonzero(info["_terminal"] & running).tolist()
        for i in finished:
            row = {k: info["terminal"][k][i].item() for k in TERMINAL_KEYS}
            row["episode"] = episode_of_row[i]
            if terminal_descent and not row["truncated"] and info["position"][i, 2] > 0:
                row.update(
                    finish_by_guidance(info, i, env_config, episode_seed(seed, row["episode"]), row)
                )
            rows.append(row)
        if info["_terminal"].any():
            mask = np.zeros(b, dtype=np.bool_)
            seeds: list[int | None] = [None] * b
            for i in finished:
                if next_episode < n_episodes:
                    episode_of_row[i] = next_episode
                    seeds[i] = episode_seed(seed, next_episode)
                    next_episode += 1
                    mask[i] = True
                else:
                    running[i] = False
            # Rows out of episodes are reset too so the batch can keep stepping.
            idle = np.flatnonzero(info["_terminal"] & ~mask)
            mask[idle] = True
            obs, _ = env.reset(seed=seeds, options={"reset_mask": mask})
    frame = pd.DataFrame(rows).sort_values("episode").reset_index(drop=True)
    return terminal_table(frame), frame


def finish_by_guidance(
    info: dict[str, Any], i: int, config: EnvConfig, seed: int, row: dict[str, Any]
) -> dict[str, Any]:
    """Terminal statistics after the optimiser lands env ``i`` from its hand-over state."""
    from lander.guidance.terminal import terminal_descent

    landing = terminal_descent(
        info["position"][i],
        info["velocity"][i],
        float(info["mass"][i]),
        config,
        rng=np.random.default_rng(seed),
    )
    landing["fuel_kg"] = row["fuel_kg"] + landing["fuel_kg"]
    landing["min_glideslope_deg"] = min(row["min_glideslope_deg"], landing["min_glideslope_deg"])
    landing["glideslope_ok"] = bool(row["glideslope_ok"] and landing["glideslope_ok"])
    if "min_glideslope_all_deg" in row:  # rows of this code's env; the plan's alone otherwise
        every = row["min_glideslope_all_deg"], landing["min_glideslope_all_deg"]
        landing["min_glideslope_all_deg"] = min(every)
        landing["glideslope_ok_all"] = bool(
            row["glideslope_ok_all"] and landing["glideslope_ok_all"]
        )
    landing["guidance_status"] = landing.pop("status")
    return landing


__all__ = ["Policy", "episode_seed", "evaluate", "finish_by_guidance", "greedy_policy"]
