"""One registry of agent kinds: a new agent is added here and works everywhere.

``lander train``, the study engine's workers and the spec validation look agents up by
preset name and talk to the :class:`AgentKind` contract only: its config type and presets,
its action space, its default search space (data, as in a spec's ``[search_space]``), how
it trains seeds and hands back greedy policies, how its policies are tested, how its
weights are saved and read back, and what it can do (demonstrations, resumable
checkpoints, layer-size parameters). Nothing outside this module asks which kind it has.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import pandas as pd

from agents.config import DQN_SEARCH_SPACE, PRESETS, AgentConfig, AgentConfigError, DQNConfig
from agents.sb3_agents import (
    PPO_PRESETS,
    PPO_SEARCH_SPACE,
    SB3_DQN_SEARCH_SPACE,
    PPOConfig,
    SB3DQNConfig,
    train_sb3,
)
from agents.search_space import ParamSpec
from lander.config import EnvConfig
from lander.demo_file import Demonstrations
from lander.vocabulary import (
    CHECKPOINT_FILE,
    LEGACY_NETWORK_FILES,
    PREVIOUS_CHECKPOINT_FILE,
    network_file,
)

if TYPE_CHECKING:
    from agents.dqn import DQNTrainer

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


class ResumableTrainer(Protocol):
    """A training run that stops and resumes from checkpoints in a folder."""

    config: Any
    env_config: EnvConfig
    seeds: list[int]
    n_episodes: int
    rows: list[dict[str, Any]]

    def run(
        self,
        max_steps: int | None = None,
        checkpoint_dir: str | Path | None = None,
        checkpoint_every_steps: int = 50_000,
        progress: Callable[[Any, float], None] | None = None,
    ) -> bool: ...


@dataclass(frozen=True)
class Checkpoints:
    """The capability to train resumably: how to start, resume and finish a run."""

    start: Callable[..., ResumableTrainer]
    """(config, env, seeds, episodes, demos) -> a :class:`ResumableTrainer`."""
    resume: Callable[..., ResumableTrainer]
    """(folder, demos, report) -> the trainer stored in the folder."""
    output: Callable[[Any], TrainOutput]
    """A finished trainer's :class:`TrainOutput`."""
    files: tuple[str, ...] = (CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE)
    """The file names a run folder's checkpoints have."""

    def holds_one(self, folder: Path) -> bool:
        """Whether ``folder`` holds a checkpoint to resume."""
        return any((folder / name).is_file() for name in self.files)

    @staticmethod
    def differences(
        trainer: ResumableTrainer, agent: Any, env: EnvConfig, seeds: Sequence[int], episodes: int
    ) -> list[str]:
        """How a stored run differs from the one asked for (empty: the same run)."""
        problems = []
        if trainer.config != agent:
            diff = [k for k, v in agent.to_dict().items() if trainer.config.to_dict()[k] != v]
            problems.append(f"hyperparameters differ ({diff})")
        if trainer.env_config != env:
            diff = [k for k, v in env.to_dict().items() if trainer.env_config.to_dict()[k] != v]
            problems.append(f"environment differs ({diff})")
        if list(trainer.seeds) != list(seeds):
            problems.append(f"seeds differ (stored {trainer.seeds})")
        if trainer.n_episodes != episodes:
            problems.append(f"episodes differ (stored {trainer.n_episodes})")
        return problems


@dataclass(frozen=True)
class AgentKind:
    """The contract of an agent kind (see the module docstring)."""

    name: str
    continuous: bool
    """Continuous actions (the continuous env) or discrete ones."""
    presets: Mapping[str, AgentConfig]
    config_type: type[AgentConfig]
    train: Callable[..., TrainOutput]
    """(config, env, seeds, episodes, demos=None) -> :class:`TrainOutput`."""
    search_space: Mapping[str, ParamSpec]
    """The default search space, in the form of a spec's ``[search_space]``."""
    search_space_name: str
    """The name a spec's ``search_space_fn`` gives the default space (stored specs)."""
    accepts_demos: bool = False
    """Trains with a demonstration file (``k_demo``, ``batch_total``)."""
    layers: str | None = None
    """The config field that ``hidden_<n>`` parameters address (None: no such parameters)."""
    checkpoints: Checkpoints | None = None
    """Resumable training (``lander train --resume``); None: a run is rerun instead."""
    policy_of: Callable[[Mapping[str, Any]], Policy] | None = None
    """The greedy policy of a saved network (a seed's tensors as :meth:`save_weights`
    writes them); None: the kind does not rebuild policies from its weights."""

    @property
    def env_id(self) -> str:
        return CONTINUOUS_ID if self.continuous else DISCRETE_ID

    def make_config(self, preset: str, overrides: Mapping[str, Any] | None = None) -> Any:
        base = self.presets[preset]
        return base.replace(**dict(overrides or {})) if overrides else base

    def config_from_dict(self, data: Mapping[str, Any]) -> Any:
        """A config from ``to_dict`` output (a Ray task, a stored run.json)."""
        return self.config_type.from_dict(data)

    def evaluate(
        self, policy: Policy, n_episodes: int, env: EnvConfig, seed: int
    ) -> tuple[pd.DataFrame, pd.DataFrame]:
        """Greedy test episodes of ``policy`` in this kind's action space (table, frame)."""
        from agents.evaluate import evaluate

        return evaluate(policy, n_episodes, config=env, seed=seed, continuous=self.continuous)

    def save_weights(self, output: TrainOutput, out: Path) -> None:
        """Every seed's network as ``out/network_seed<k>.pt``."""
        import torch

        out.mkdir(parents=True, exist_ok=True)
        for seed, weights in zip(output.seeds, output.weights, strict=True):
            torch.save(weights, out / network_file(seed))

    def load_weights(self, folder: Path, seed: int) -> dict[str, Any]:
        """A seed's saved network from ``folder``, under its current or an older name."""
        import torch

        names = [network_file(seed), *(n.format(seed=seed) for n in LEGACY_NETWORK_FILES)]
        for name in names:
            if (folder / name).is_file():
                return dict(torch.load(folder / name, weights_only=True))
        raise FileNotFoundError(f"{folder}: no network of seed {seed} (looked for {names})")


def _dqn_output(trainer: DQNTrainer) -> TrainOutput:
    from agents.evaluate import greedy_policy
    from agents.qnet import select

    result = trainer.result()
    seeds = result.seeds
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


def _dqn_policy(weights: Mapping[str, Any]) -> Policy:
    from agents.evaluate import greedy_policy

    return greedy_policy([weights[f"p{j}"][None] for j in range(len(weights))])


def _train_dqn(
    config: DQNConfig,
    env: EnvConfig,
    seeds: Sequence[int],
    episodes: int,
    demos: Demonstrations | None = None,
) -> TrainOutput:
    from agents.dqn import DQNTrainer

    trainer = DQNTrainer(config, env, seeds, episodes, demos)
    trainer.run()
    return _dqn_output(trainer)


def _start_dqn(*args: Any, **kwargs: Any) -> ResumableTrainer:
    from agents.dqn import DQNTrainer

    return DQNTrainer(*args, **kwargs)


def _resume_dqn(*args: Any, **kwargs: Any) -> ResumableTrainer:
    from agents.dqn import DQNTrainer

    return DQNTrainer.load_checkpoint(*args, **kwargs)


def _sb3_trainer(algorithm: str, kind: str) -> Callable[..., TrainOutput]:
    def train(
        config: Any,
        env: EnvConfig,
        seeds: Sequence[int],
        episodes: int,
        demos: Demonstrations | None = None,
    ) -> TrainOutput:
        if demos is not None:
            raise AgentConfigError(f"the {kind} agent does not use demonstrations")
        result = train_sb3(algorithm, config, env, seeds, episodes)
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
    "dqn": AgentKind(
        "dqn",
        continuous=False,
        presets=PRESETS,
        config_type=DQNConfig,
        train=_train_dqn,
        search_space=DQN_SEARCH_SPACE,
        search_space_name="sample_dqn_params",
        accepts_demos=True,
        layers="hidden",
        checkpoints=Checkpoints(_start_dqn, _resume_dqn, _dqn_output),
        policy_of=_dqn_policy,
    ),
    "ppo": AgentKind(
        "ppo",
        continuous=True,
        presets=PPO_PRESETS,
        config_type=PPOConfig,
        train=_sb3_trainer("ppo", "ppo"),
        search_space=PPO_SEARCH_SPACE,
        search_space_name="sample_ppo_params",
    ),
    "sb3-dqn": AgentKind(
        "sb3-dqn",
        continuous=False,
        presets={"sb3-dqn": SB3DQNConfig()},
        config_type=SB3DQNConfig,
        train=_sb3_trainer("dqn", "sb3-dqn"),
        search_space=SB3_DQN_SEARCH_SPACE,
        search_space_name="sample_sb3_dqn_params",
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


__all__ = [
    "AGENTS",
    "CONTINUOUS_ID",
    "DISCRETE_ID",
    "AgentKind",
    "Checkpoints",
    "ResumableTrainer",
    "TrainOutput",
    "all_presets",
    "check_env_id",
    "kind_of",
]
