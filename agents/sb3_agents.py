"""stable-baselines3 agents: PPO on the continuous env and SB3's DQN as a reference.

Each seed is trained by SB3 for a number of *episodes*, like our DQN: PPO on ``n_envs``
environments of our numpy vector env (``agents.sb3_vec.LanderVecEnv``; SB3's DummyVecEnv
with ``vec_env = "sb3"``), SB3's DQN on one ``PoweredDescentEnv``. A callback collects the
terminal statistics of every episode that ends, in any of the environments, into rows of
the shared learning-curve format and stops training after the last episode.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from agents.config import AgentConfigError, check_field_types, replace_fields
from lander.config import EnvConfig
from lander.core import TERMINAL_KEYS
from lander.env import PoweredDescentEnv


@dataclass(frozen=True)
class PPOConfig:
    """SB3 PPO hyperparameters (names as in SB3), validated on construction."""

    learning_rate: float = 3e-4
    n_steps: int = 2048
    batch_size: int = 64
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    net_arch: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    log_std_init: float = 0.0
    n_envs: int = 1
    """Environments per seed."""
    vec_env: str = "lander"
    """``lander`` (default): our numpy vector env behind SB3's VecEnv
    (``agents.sb3_vec.LanderVecEnv``), 1.2x SB3's DummyVecEnv for PPO here
    (benchmarks/ppo_vec_env.py); ``sb3``: SB3's DummyVecEnv of single envs."""

    def __post_init__(self) -> None:
        check_field_types(self)
        object.__setattr__(self, "net_arch", tuple(int(n) for n in self.net_arch))
        checks = [
            ("learning_rate", self.learning_rate > 0 and math.isfinite(self.learning_rate), "> 0"),
            ("n_steps", self.n_steps > 1, "an integer > 1"),
            (
                "batch_size",
                1 < self.batch_size <= self.n_steps,
                f"in (1, n_steps = {self.n_steps}]",
            ),
            ("n_epochs", self.n_epochs >= 1, "an integer >= 1"),
            ("gamma", 0 < self.gamma <= 1, "in (0, 1]"),
            ("gae_lambda", 0 <= self.gae_lambda <= 1, "in [0, 1]"),
            ("clip_range", self.clip_range > 0, "> 0"),
            ("ent_coef", self.ent_coef >= 0, ">= 0"),
            ("vf_coef", self.vf_coef >= 0, ">= 0"),
            ("max_grad_norm", self.max_grad_norm > 0, "> 0"),
            ("net_arch", len(self.net_arch) >= 1 and min(self.net_arch) > 0, "sizes > 0"),
            ("activation", self.activation in ("tanh", "relu"), "'tanh' or 'relu'"),
            ("n_envs", self.n_envs >= 1, "an integer >= 1"),
            ("vec_env", self.vec_env in ("sb3", "lander"), "'sb3' or 'lander'"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise AgentConfigError(
                    f"{name} = {getattr(self, name)!r} is invalid; allowed: {allowed}"
                )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **overrides: Any) -> PPOConfig:
        return replace_fields(self, "PPO", overrides)


@dataclass(frozen=True)
class SB3DQNConfig:
    """SB3 DQN with the thesis's hyperparameters mapped onto SB3's (see README)."""

    hidden: tuple[int, ...] = (150, 65, 165)
    lr: float = 2.08e-5
    target_sync_steps: int = 65
    eps_start: float = 0.269
    eps_fraction: float = 0.5
    """SB3 decays epsilon over a fraction of the timestep budget, not over episodes."""
    gamma: float = 0.926
    batch_size: int = 104
    replay_capacity: int = 100_000

    def __post_init__(self) -> None:
        check_field_types(self)
        object.__setattr__(self, "hidden", tuple(int(n) for n in self.hidden))
        if not (
            self.lr > 0
            and self.batch_size > 0
            and 0 < self.gamma <= 1
            and 0 < self.eps_fraction <= 1
            and min(self.hidden) > 0
        ):
            raise AgentConfigError(f"invalid SB3 DQN hyperparameters: {self}")

    @classmethod
    def from_dqn(cls, c: Any, eps_fraction: float = 0.5) -> SB3DQNConfig:
        """The mapping of one of our DQN configs onto SB3's (README: what cannot map)."""
        return cls(
            hidden=c.hidden,
            lr=c.lr,
            target_sync_steps=c.target_sync_steps,
            eps_start=c.eps_start,
            eps_fraction=eps_fraction,
            gamma=c.gamma,
            batch_size=c.batch_size,
            replay_capacity=c.replay_capacity,
        )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **overrides: Any) -> SB3DQNConfig:
        return replace_fields(self, "SB3 DQN", overrides)


PPO_PRESETS: dict[str, PPOConfig] = {
    "ppo-default": PPOConfig(),
    # Gaudet et al. (2020) as far as the thesis describes it: PPO with tanh networks on
    # this formulation. Layer sizes follow their 10 x obs / 10 x act rule (our reading).
    "ppo-gaudet": PPOConfig(
        net_arch=(50, 39, 30),
        activation="tanh",
        gamma=0.95,
        learning_rate=1e-4,
        n_steps=4096,
        batch_size=256,
    ),
}


@dataclass
class EpisodeRecorder:
    """An SB3 callback body: collect terminal rows, stop after ``n_episodes``."""

    seed: int
    n_episodes: int
    rows: list[dict[str, Any]] = field(default_factory=list)
    envs: list[int] = field(default_factory=list)
    """Per row, the index of the environment (of the model's vector env) it came from."""

    def __call__(self, infos: Sequence[dict[str, Any]]) -> bool:
        for env_index, info in enumerate(infos):
            terminal = info.get("terminal")
            if terminal is None:
                continue
            self.envs.append(env_index)
            row = {
                "seed": self.seed,
                "episode": len(self.rows) + 1,
                "return": terminal["episode_return"],
                "steps": terminal["episode_steps"],
                "epsilon": float("nan"),
                "mean_loss": float("nan"),
            }
            row.update(
                {
                    k: terminal[k]
                    for k in TERMINAL_KEYS
                    if k not in ("episode_return", "episode_steps")
                }
            )
            self.rows.append(row)
        return len(self.rows) < self.n_episodes


def episode_callback(recorder: EpisodeRecorder) -> Any:
    """An SB3 callback that feeds ``recorder`` and stops once it has its episodes."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Stop(BaseCallback):
        def _on_step(self) -> bool:
            return recorder(self.locals.get("infos", []))

    return _Stop()


def make_model(kind: str, config: Any, env_config: EnvConfig, seed: int) -> Any:
    """A seeded SB3 model on our env.

    PPO trains on ``config.n_envs`` continuous environments: our numpy vector env behind
    SB3's VecEnv (:class:`agents.sb3_vec.LanderVecEnv`) by default, SB3's DummyVecEnv with
    ``vec_env = "sb3"``. SB3's DQN trains on one discrete env.
    """
    from stable_baselines3 import DQN, PPO

    if kind == "ppo":
        c = config
        act = torch.nn.Tanh if c.activation == "tanh" else torch.nn.ReLU
        return PPO(
            "MlpPolicy",
            _vec_env(c, env_config, seed),
            learning_rate=c.learning_rate,
            n_steps=c.n_steps,
            batch_size=c.batch_size,
            n_epochs=c.n_epochs,
            gamma=c.gamma,
            gae_lambda=c.gae_lambda,
            clip_range=c.clip_range,
            ent_coef=c.ent_coef,
            vf_coef=c.vf_coef,
            max_grad_norm=c.max_grad_norm,
            seed=seed,
            device="cpu",
            policy_kwargs={
                "net_arch": list(c.net_arch),
                "activation_fn": act,
                "log_std_init": c.log_std_init,
            },
            verbose=0,
        )
    c = config
    env = PoweredDescentEnv(config=env_config, continuous=False)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return DQN(
        "MlpPolicy",
        env,
        learning_rate=c.lr,
        buffer_size=c.replay_capacity,
        learning_starts=c.batch_size,
        batch_size=c.batch_size,
        gamma=c.gamma,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=c.target_sync_steps,
        exploration_initial_eps=c.eps_start,
        exploration_final_eps=0.0,
        exploration_fraction=c.eps_fraction,
        seed=seed,
        device="cpu",
        verbose=0,
        policy_kwargs={
            "net_arch": list(c.hidden),
            "activation_fn": torch.nn.Tanh,
            "optimizer_class": torch.optim.RMSprop,
            "optimizer_kwargs": {"alpha": 0.9, "eps": 1e-7},
        },
    )


def _vec_env(c: PPOConfig, env_config: EnvConfig, seed: int) -> Any:
    seeds = [seed * 1000 + i for i in range(c.n_envs)]
    if c.vec_env == "lander":
        from agents.sb3_vec import LanderVecEnv

        return LanderVecEnv(env_config, seeds)
    from stable_baselines3.common.vec_env import DummyVecEnv

    vec = DummyVecEnv(
        [lambda: PoweredDescentEnv(config=env_config, continuous=True) for _ in seeds]
    )
    vec.seed(seeds[0])
    return vec


@dataclass
class SB3Result:
    episodes: pd.DataFrame
    models: list[Any]
    seeds: list[int]
    diverged: dict[int, int] = field(default_factory=dict)

    def policy(self, index: int) -> Callable[[np.ndarray], np.ndarray]:
        model = self.models[index]

        def act(obs: np.ndarray) -> np.ndarray:
            action, _ = model.predict(obs, deterministic=True)
            return np.asarray(action)

        return act


def train_sb3(
    kind: str,
    config: Any,
    env_config: EnvConfig,
    seeds: Sequence[int],
    n_episodes: int,
    max_steps_per_episode: int | None = None,
    out: Path | None = None,
) -> SB3Result:
    """Train one SB3 model per seed for ``n_episodes`` episodes each."""
    rows: list[dict[str, Any]] = []
    models = []
    for seed in seeds:
        torch.manual_seed(seed)
        model = make_model(kind, config, env_config, int(seed))
        recorder = EpisodeRecorder(int(seed), n_episodes)
        budget = n_episodes * (max_steps_per_episode or env_config.max_steps)
        model.learn(total_timesteps=budget, callback=episode_callback(recorder))
        rows.extend(recorder.rows[:n_episodes])
        models.append(model)
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            torch.save(model.policy.state_dict(), out / f"policy_seed{seed}.pt")
    frame = pd.DataFrame(rows).sort_values(["seed", "episode"]).reset_index(drop=True)
    return SB3Result(frame, models, [int(s) for s in seeds])


def sample_ppo_params(trial: Any) -> dict[str, Any]:
    """A define-by-run PPO search space in the style of rl-baselines3-zoo."""
    batch_size = trial.suggest_categorical("batch_size", [32, 64, 128, 256])
    n_steps = trial.suggest_categorical("n_steps", [256, 512, 1024, 2048])
    gamma = 1 - trial.suggest_float("one_minus_gamma", 1e-3, 0.1, log=True)
    trial.set_user_attr("gamma", gamma)
    return {
        "batch_size": min(batch_size, n_steps),
        "n_steps": n_steps,
        "gamma": gamma,
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 0.1, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 20]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98]),
        "net_arch": {"small": (64, 64), "medium": (256, 256)}[
            trial.suggest_categorical("net_arch", ["small", "medium"])
        ],
    }


__all__ = [
    "PPO_PRESETS",
    "EpisodeRecorder",
    "PPOConfig",
    "SB3DQNConfig",
    "SB3Result",
    "episode_callback",
    "make_model",
    "sample_ppo_params",
    "train_sb3",
]
