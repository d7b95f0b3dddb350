"""One registry of agent kinds: a new agent is added here and works everywhere.

``lander train``, the study engine's workers and the spec validation look agents up by
preset name; each kind knows its presets, how to build its config, which action space it
needs, and how to train seeds and hand back greedy policies.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.config import PRESETS, AgentConfigError, DQNConfig
from agents.sb3_agents import PPO_PRESETS, PPOConfig, SB3DQNConfig, sample_ppo_params, train_sb3
from lander.config import EnvConfig
from lander.demo_file import Demonstrations

DISCRETE_ID = "lander/PoweredDescent-v0"
CONTINUOUS_ID = "lander/PoweredDescentContinuous-v0"
Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class TrainOutput:
    """What every agent kind returns: curves, one greedy policy per seed, divergences."""

    episodes: pd.DataFrame
    policies: list[Policy]
    seeds: list[int]
    diverged: dict[int, int] = field(default_factory=dict)
    weights: list[dict[str, Any]] = field(default_factory=list)
    """Per seed, tensors to save as the seed's network artifact."""


@dataclass(frozen=True)
class AgentKind:
    name: str
    continuous: bool
    presets: Mapping[str, Any]
    config_type: type
    train: Callable[..., TrainOutput]
    search_spaces: Mapping[str, Callable[[Any], dict[str, Any]]] = field(default_factory=dict)

    @property
    def env_id(self) -> str:
        return CONTINUOUS_ID if self.continuous else DISCRETE_ID

    def make_config(self, preset: str, overrides: Mapping[str, Any] | None = None) -> Any:
        base = self.presets[preset]
        return base.replace(**dict(overrides or {})) if overrides else base

    def config_from_dict(self, data: Mapping[str, Any]) -> Any:
        return self.config_type(**dict(data))


def _train_dqn(
    config: DQNConfig,
    env: EnvConfig,
    seeds: Sequence[int],
    episodes: int,
    demos: Demonstrations | None = None,
) -> TrainOutput:
    from agents.dqn import DQNTrainer
    from agents.evaluate import greedy_policy
    from agents.qnet import select

    trainer = DQNTrainer(config, env, seeds, episodes, demos)
    trainer.run()
    result = trainer.result()
    return TrainOutput(
        result.episodes,
        [greedy_policy(result.params, i) for i in range(len(seeds))],
        list(seeds),
        result.diverged,
        [
            {f"p{j}": p[0].contiguous() for j, p in enumerate(select(result.params, [i]))}
            for i in range(len(seeds))
        ],
    )


def _sb3_trainer(kind: str) -> Callable[..., TrainOutput]:
    def train(
        config: Any,
        env: EnvConfig,
        seeds: Sequence[int],
        episodes: int,
        demos: Demonstrations | None = None,
    ) -> TrainOutput:
        if demos is not None:
            raise AgentConfigError(f"the {kind} agent does not use demonstrations")
        result = train_sb3(kind, config, env, seeds, episodes)
        return TrainOutput(
            result.episodes,
            [result.policy(i) for i in range(len(seeds))],
            result.seeds,
            weights=[
                {k: v.detach().clone() for k, v in m.policy.state_dict().items()}
                for m in result.models
            ],
        )

    return train


AGENTS: dict[str, AgentKind] = {
    "dqn": AgentKind("dqn", False, PRESETS, DQNConfig, _train_dqn),
    "ppo": AgentKind(
        "ppo",
        True,
        PPO_PRESETS,
        PPOConfig,
        _sb3_trainer("ppo"),
        {"sample_ppo_params": sample_ppo_params},
    ),
    "sb3-dqn": AgentKind(
        "sb3-dqn", False, {"sb3-dqn": SB3DQNConfig()}, SB3DQNConfig, _sb3_trainer("dqn")
    ),
}


def all_presets() -> list[str]:
    return sorted(p for kind in AGENTS.values() for p in kind.presets)


def kind_of(preset: str) -> AgentKind:
    """The agent kind that owns a preset name."""
    for kind in AGENTS.values():
        if preset in kind.presets:
            return kind
    raise AgentConfigError(f"preset = {preset!r} is unknown; allowed: {all_presets()}")


def check_env_id(preset: str, env_id: str | None) -> str:
    """The env id a preset needs; a mismatching ``env_id`` is an error naming the right one."""
    kind = kind_of(preset)
    if env_id is not None and env_id != kind.env_id:
        raise AgentConfigError(f"preset {preset!r} ({kind.name}) needs {kind.env_id}, not {env_id}")
    return kind.env_id


def save_weights(output: TrainOutput, out: Path) -> None:
    import torch

    out.mkdir(parents=True, exist_ok=True)
    for seed, weights in zip(output.seeds, output.weights, strict=True):
        torch.save(weights, out / f"network_seed{seed}.pt")


__all__ = [
    "AGENTS",
    "CONTINUOUS_ID",
    "DISCRETE_ID",
    "AgentKind",
    "TrainOutput",
    "all_presets",
    "check_env_id",
    "kind_of",
    "save_weights",
]
