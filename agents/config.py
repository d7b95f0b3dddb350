"""DQN hyperparameters (Algorithm 1, docs/agents.md) and the thesis's named sets."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field, model_validator

from agents.search_space import ParamSpec
from lander.configmodel import (
    Allowed,
    ConfigError,
    ConfigModel,
    Count,
    Fraction,
    LayerSizes,
    NonNegativeInt,
    Positive,
    require,
)


class AgentConfigError(ConfigError):
    """An invalid hyperparameter; the message names it and what is allowed."""


class AgentConfig(ConfigModel):
    """Base of the agents' hyperparameter sets: their errors are :class:`AgentConfigError`."""

    config_error = AgentConfigError


class DQNConfig(AgentConfig):
    """Hyperparameters of DQN (Algorithm 1) and DQN with demonstrations (Algorithm 2)."""

    config_label = "DQN"

    hidden: LayerSizes = (100, 150, 100)
    """Hidden layer sizes N1, N2, ... (tanh); any depth >= 1."""
    lr: Positive = 2e-5
    """RMSprop learning rate (alpha in the thesis tables)."""
    target_sync_steps: Count = 65
    """C: environment steps between copies of the online network to the target network."""
    eps_start: Fraction = 0.5
    """epsilon_0 of Eq. 2.11."""
    eps_final: Fraction = 0.0
    """epsilon_f of Eq. 2.11 (0 in the thesis)."""
    eps_decay_episodes: Count = 2000
    """N_eps: episodes over which epsilon falls linearly from eps_start to eps_final."""
    gamma: Fraction = 0.95
    """Discount factor."""
    batch_size: Annotated[int, Field(ge=0), Allowed("an integer > 0 (0 only with k_demo > 0)")] = (
        100
    )
    """k: transitions drawn from the agent's replay memory per update (0 with k_demo > 0:
    demonstrations only, the k_demo = 104 case of §5.4.3)."""
    k_demo: NonNegativeInt = 0
    """Transitions drawn from the demonstration memory per update (Algorithm 2)."""
    replay_capacity: Count = 100_000
    """FIFO replay memory size per seed (the thesis does not state it; decision)."""
    bootstrap_truncation: bool = True
    """Bootstrap from the next state at the step limit; False treats it as terminal (thesis)."""
    rms_alpha: Annotated[float, Field(gt=0, lt=1), Allowed("a number in (0, 1)")] = 0.9
    """RMSprop decay of the squared-gradient average (TensorFlow/Keras default)."""
    rms_eps: Positive = 1e-7
    """RMSprop epsilon (TensorFlow/Keras default)."""

    @model_validator(mode="after")
    def _consistent(self) -> DQNConfig:
        require(
            self.batch_size > 0 or self.k_demo > 0,
            "batch_size",
            self.batch_size,
            "an integer > 0 (0 only with k_demo > 0)",
        )
        require(
            self.replay_capacity >= self.batch_size,
            "replay_capacity",
            self.replay_capacity,
            f">= batch_size = {self.batch_size}",
        )
        return self

    def epsilon(self, episode: int) -> float:
        """Eq. 2.11: exploration probability after ``episode`` completed episodes."""
        decayed = self.eps_start - episode / self.eps_decay_episodes * (
            self.eps_start - self.eps_final
        )
        return max(decayed, self.eps_final)


def _set(
    n1: int,
    n2: int,
    n3: int,
    lr: float,
    c: int,
    e0: float,
    ne: int,
    g: float,
    k: int,
    k_demo: int = 0,
) -> DQNConfig:
    return DQNConfig(
        hidden=(n1, n2, n3),
        lr=lr,
        target_sync_steps=c,
        eps_start=e0,
        eps_decay_episodes=ne,
        gamma=g,
        batch_size=k,
        k_demo=k_demo,
    )


#: The hyperparameter sets of the thesis (Tables 4.3, 4.6 and 6.1; docs/agents.md), by name.
PRESETS: dict[str, DQNConfig] = {
    "untuned": _set(100, 150, 100, 2e-5, 65, 0.5, 2000, 0.95, 100),
    "area-optimised": _set(212, 80, 218, 3.96e-5, 70, 0.367, 300, 0.914, 58),
    "reward-optimised": _set(150, 65, 165, 2.08e-5, 65, 0.269, 2700, 0.926, 104),
    "raw-area": _set(105, 150, 165, 4.67e-5, 65, 0.441, 1850, 0.941, 95),
    "raw-reward": _set(120, 200, 130, 3.89e-5, 65, 0.316, 900, 0.923, 120),
    "pretraining": _set(300, 200, 300, 1e-5, 65, 0.8, 4000, 0.926, 78, k_demo=26),
}

#: The environment each set was tuned or used in (scenario and overrides), per the thesis.
PRESET_ENVIRONMENTS: dict[str, tuple[str, dict[str, Any]]] = {
    "untuned": ("nominal", {"observation": "shaped"}),
    "area-optimised": ("nominal", {"observation": "shaped", "tmax_xy_n": 12_000.0}),
    "reward-optimised": ("nominal", {"observation": "shaped", "tmax_xy_n": 11_000.0}),
    "raw-area": ("nominal", {"observation": "raw", "tmax_xy_n": 12_000.0}),
    "raw-reward": ("nominal", {"observation": "raw", "tmax_xy_n": 11_000.0}),
    "pretraining": ("disturbed", {"observation": "raw"}),
}


#: DQN's default search space: the chapter-4 TPE ranges (studies/specs/ch4-*.toml).
DQN_SEARCH_SPACE: dict[str, ParamSpec] = {
    **{f"hidden_{n}": ParamSpec(type="int", low=50, high=300, step=5) for n in (1, 2, 3)},
    "lr": ParamSpec(type="float", low=5e-6, high=1e-4, log=True),
    "target_sync_steps": ParamSpec(type="int", low=40, high=100, step=5),
    "eps_start": ParamSpec(type="float", low=0.1, high=0.9),
    "eps_decay_episodes": ParamSpec(type="int", low=100, high=3000, step=50),
    "gamma": ParamSpec(type="float", low=0.9, high=0.99),
    "batch_size": ParamSpec(type="int", low=32, high=128),
}


def get_preset(name: str, **overrides: Any) -> DQNConfig:
    """A named hyperparameter set, with any field overridden."""
    if name not in PRESETS:
        raise AgentConfigError(f"preset = {name!r} is unknown; allowed: {sorted(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]


__all__ = [
    "DQN_SEARCH_SPACE",
    "PRESETS",
    "PRESET_ENVIRONMENTS",
    "AgentConfig",
    "AgentConfigError",
    "DQNConfig",
    "get_preset",
]
