"""DQN hyperparameters (Algorithm 1, docs/agents.md) and the thesis's named sets."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any


class AgentConfigError(ValueError):
    """An invalid hyperparameter; the message names it and what is allowed."""


_TYPE_NAMES = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "tuple[int, ...]": "a list of integers",
}


def _has_type(value: Any, annotation: str) -> bool:
    if annotation == "float":
        return isinstance(value, int | float) and not isinstance(value, bool)
    if annotation == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation == "bool":
        return isinstance(value, bool)
    if annotation == "str":
        return isinstance(value, str)
    if annotation == "tuple[int, ...]":
        return isinstance(value, list | tuple) and all(
            isinstance(n, int) and not isinstance(n, bool) for n in value
        )
    return True


def check_field_types(config: Any) -> None:
    """Every field of a hyperparameter dataclass has its declared type, or an error naming it."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        annotation = str(f.type)
        if not _has_type(value, annotation):
            raise AgentConfigError(
                f"{f.name} = {value!r} has the wrong type; allowed: {_TYPE_NAMES[annotation]}"
            )


def replace_fields(config: Any, label: str, overrides: dict[str, Any]) -> Any:
    """``dataclasses.replace`` with unknown fields reported in one line naming the allowed."""
    names = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise AgentConfigError(f"unknown {label} field(s) {unknown}; allowed: {sorted(names)}")
    return dataclasses.replace(config, **overrides)


@dataclass(frozen=True)
class DQNConfig:
    """Hyperparameters of DQN (Algorithm 1) and DQN with demonstrations (Algorithm 2)."""

    hidden: tuple[int, ...] = (100, 150, 100)
    """Hidden layer sizes N1, N2, ... (tanh); any depth >= 1."""
    lr: float = 2e-5
    """RMSprop learning rate (alpha in the thesis tables)."""
    target_sync_steps: int = 65
    """C: environment steps between copies of the online network to the target network."""
    eps_start: float = 0.5
    """epsilon_0 of Eq. 2.11."""
    eps_final: float = 0.0
    """epsilon_f of Eq. 2.11 (0 in the thesis)."""
    eps_decay_episodes: int = 2000
    """N_eps: episodes over which epsilon falls linearly from eps_start to eps_final."""
    gamma: float = 0.95
    """Discount factor."""
    batch_size: int = 100
    """k: transitions drawn from the agent's replay memory per update (0 with k_demo > 0:
    demonstrations only, the k_demo = 104 case of §5.4.3)."""
    k_demo: int = 0
    """Transitions drawn from the demonstration memory per update (Algorithm 2)."""
    replay_capacity: int = 100_000
    """FIFO replay memory size per seed (the thesis does not state it; decision)."""
    bootstrap_truncation: bool = True
    """Bootstrap from the next state at the step limit; False treats it as terminal (thesis)."""
    rms_alpha: float = 0.9
    """RMSprop decay of the squared-gradient average (TensorFlow/Keras default)."""
    rms_eps: float = 1e-7
    """RMSprop epsilon (TensorFlow/Keras default)."""

    def __post_init__(self) -> None:
        check_field_types(self)
        object.__setattr__(self, "hidden", tuple(self.hidden))
        _validate(self)

    def replace(self, **overrides: Any) -> DQNConfig:
        return replace_fields(self, "DQN", overrides)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def epsilon(self, episode: int) -> float:
        """Eq. 2.11: exploration probability after ``episode`` completed episodes."""
        decayed = self.eps_start - episode / self.eps_decay_episodes * (
            self.eps_start - self.eps_final
        )
        return max(decayed, self.eps_final)


def _fail(name: str, value: Any, allowed: str) -> None:
    raise AgentConfigError(f"{name} = {value!r} is invalid; allowed: {allowed}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _validate(c: DQNConfig) -> None:
    if not c.hidden or not all(_is_int(n) and n > 0 for n in c.hidden):
        _fail("hidden", c.hidden, "one or more layer sizes, each an integer > 0")
    if not (isinstance(c.lr, int | float) and math.isfinite(c.lr) and c.lr > 0):
        _fail("lr", c.lr, "a finite number > 0")
    for name in ("target_sync_steps", "eps_decay_episodes", "replay_capacity"):
        v = getattr(c, name)
        if not (_is_int(v) and v > 0):
            _fail(name, v, "an integer > 0")
    if not (_is_int(c.k_demo) and c.k_demo >= 0):
        _fail("k_demo", c.k_demo, "an integer >= 0")
    if not (_is_int(c.batch_size) and (c.batch_size > 0 or (c.batch_size == 0 and c.k_demo > 0))):
        _fail("batch_size", c.batch_size, "an integer > 0 (0 only with k_demo > 0)")
    for name in ("eps_start", "eps_final"):
        v = getattr(c, name)
        if not (isinstance(v, int | float) and 0.0 <= v <= 1.0):
            _fail(name, v, "a number in [0, 1]")
    if not (0.0 <= c.gamma <= 1.0):
        _fail("gamma", c.gamma, "a number in [0, 1]")
    if not (0.0 < c.rms_alpha < 1.0):
        _fail("rms_alpha", c.rms_alpha, "a number in (0, 1)")
    if not (c.rms_eps > 0):
        _fail("rms_eps", c.rms_eps, "a number > 0")
    if c.replay_capacity < c.batch_size:
        _fail("replay_capacity", c.replay_capacity, f">= batch_size = {c.batch_size}")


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


def get_preset(name: str, **overrides: Any) -> DQNConfig:
    """A named hyperparameter set, with any field overridden."""
    if name not in PRESETS:
        raise AgentConfigError(f"preset = {name!r} is unknown; allowed: {sorted(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]


__all__ = [
    "PRESETS",
    "PRESET_ENVIRONMENTS",
    "AgentConfigError",
    "DQNConfig",
    "check_field_types",
    "get_preset",
    "replace_fields",
]
