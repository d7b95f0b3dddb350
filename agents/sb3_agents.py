"""stable-baselines3 agents: PPO on the continuous env and SB3's DQN as a reference.

Each seed is trained by SB3 for a number of *episodes*, like our DQN: PPO on ``n_envs``
environments of our numpy vector env (``agents.sb3_vec.LanderVecEnv``; SB3's DummyVecEnv
with ``vec_env = "sb3"``), SB3's DQN on one ``PoweredDescentEnv``. A callback collects the
terminal statistics of every episode that ends, in any of the environments, into rows of
the shared learning-curve format and stops training after the last episode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
import pandas as pd
from pydantic import Field, model_validator

from agents.config import AgentConfig, AgentConfigError
from agents.search_space import ParamSpec
from lander.config import EnvConfig
from lander.configmodel import (
    Allowed,
    Count,
    Fraction,
    LayerSizes,
    Number,
    Positive,
    require,
)
from lander.core import TERMINAL_KEYS
from lander.env import PoweredDescentEnv


class PPOConfig(AgentConfig):
    """SB3 PPO hyperparameters (names as in SB3), validated on construction."""

    config_label = "PPO"

    learning_rate: Positive = 3e-4
    n_steps: Annotated[int, Field(gt=1), Allowed("an integer > 1")] = 2048
    batch_size: Annotated[int, Field(gt=1), Allowed("an integer in (1, n_steps]")] = 64
    n_epochs: Count = 10
    gamma: Annotated[float, Field(gt=0, le=1), Allowed("a number in (0, 1]")] = 0.99
    gae_lambda: Fraction = 0.95
    clip_range: Annotated[float, Field(gt=0), Allowed("a number > 0")] = 0.2
    ent_coef: Annotated[float, Field(ge=0), Allowed("a number >= 0")] = 0.0
    vf_coef: Annotated[float, Field(ge=0), Allowed("a number >= 0")] = 0.5
    max_grad_norm: Annotated[float, Field(gt=0), Allowed("a number > 0")] = 0.5
    net_arch: LayerSizes = (64, 64)
    activation: Literal["tanh", "relu"] = "tanh"
    log_std_init: Number = 0.0
    n_envs: Count = 1
    """Environments per seed."""
    vec_env: Literal["sb3", "lander"] = "lander"
    """``lander`` (default): our numpy vector env behind SB3's VecEnv
    (``agents.sb3_vec.LanderVecEnv``), 1.2x SB3's DummyVecEnv for PPO here
    (benchmarks/ppo_vec_env.py); ``sb3``: SB3's DummyVecEnv of single envs."""

    @model_validator(mode="after")
    def _consistent(self) -> PPOConfig:
        require(
            self.batch_size <= self.n_steps,
            "batch_size",
            self.batch_size,
            f"an integer in (1, n_steps = {self.n_steps}]",
        )
        return self


class SB3DQNConfig(AgentConfig):
    """SB3 DQN with the thesis's hyperparameters mapped onto SB3's (see README)."""

    config_label = "SB3 DQN"

    hidden: LayerSizes = (150, 65, 165)
    lr: Positive = 2.08e-5
    target_sync_steps: Count = 65
    eps_start: Fraction = 0.269
    eps_fraction: Annotated[float, Field(gt=0, le=1), Allowed("a number in (0, 1]")] = 0.5
    """SB3 decays epsilon over a fraction of the timestep budget, not over episodes."""
    gamma: Annotated[float, Field(gt=0, le=1), Allowed("a number in (0, 1]")] = 0.926
    batch_size: Count = 104
    replay_capacity: Count = 100_000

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


def ppo_model(config: PPOConfig, env_config: EnvConfig, seed: int) -> Any:
    """A seeded SB3 PPO on ``config.n_envs`` continuous environments: our numpy vector env
    behind SB3's VecEnv (:class:`agents.sb3_vec.LanderVecEnv`) by default, SB3's
    DummyVecEnv with ``vec_env = "sb3"``."""
    import torch
    from stable_baselines3 import PPO

    c = config
    from agents.kernels import Tanh

    act = Tanh if c.activation == "tanh" else torch.nn.ReLU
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


def dqn_model(config: SB3DQNConfig, env_config: EnvConfig, seed: int) -> Any:
    """A seeded SB3 DQN on one discrete env."""
    import torch
    from stable_baselines3 import DQN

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
            # torch's own tanh: this is SB3's DQN as SB3 computes it, the benchmarks' reference.
            "activation_fn": torch.nn.Tanh,
            "optimizer_class": torch.optim.RMSprop,
            "optimizer_kwargs": {"alpha": 0.9, "eps": 1e-7},
        },
    )


#: SB3's algorithms by their SB3 names, with the model each builds on our env.
SB3_ALGORITHMS: dict[str, Callable[[Any, EnvConfig, int], Any]] = {
    "ppo": ppo_model,
    "dqn": dqn_model,
}


def make_model(algorithm: str, config: Any, env_config: EnvConfig, seed: int) -> Any:
    """A seeded SB3 model of ``algorithm`` (a key of :data:`SB3_ALGORITHMS`) on our env."""
    if algorithm not in SB3_ALGORITHMS:
        raise AgentConfigError(
            f"SB3 algorithm {algorithm!r} is unknown; allowed: {sorted(SB3_ALGORITHMS)}"
        )
    from stable_baselines3.common.logger import Logger

    model = SB3_ALGORITHMS[algorithm](config, env_config, seed)
    # Without a logger of its own, learn() makes an empty SB3-<time> folder in the
    # system's temp folder on every call; ours writes nothing anywhere.
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def _vec_env(c: PPOConfig, env_config: EnvConfig, seed: int) -> Any:
    # The model reseeds its VecEnv with seed + i on construction (SB3's set_random_seed ->
    # VecEnv.seed), whatever the env was built with; building it with those seeds already
    # says so instead of deriving seeds that never take effect.
    seeds = [seed + i for i in range(c.n_envs)]
    if c.vec_env == "lander":
        from agents.sb3_vec import LanderVecEnv

        return LanderVecEnv(env_config, seeds)
    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv(
        [lambda: PoweredDescentEnv(config=env_config, continuous=True) for _ in seeds]
    )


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
    algorithm: str,
    config: Any,
    env_config: EnvConfig,
    seeds: Sequence[int],
    n_episodes: int,
) -> SB3Result:
    """Train one SB3 model of ``algorithm`` per seed for ``n_episodes`` episodes each."""
    import torch

    rows: list[dict[str, Any]] = []
    models = []
    for seed in seeds:
        torch.manual_seed(seed)
        model = make_model(algorithm, config, env_config, int(seed))
        recorder = EpisodeRecorder(int(seed), n_episodes)
        budget = n_episodes * env_config.max_steps  # the callback stops at n_episodes
        model.learn(total_timesteps=budget, callback=episode_callback(recorder))
        rows.extend(recorder.rows[:n_episodes])
        models.append(model)
    frame = pd.DataFrame(rows).sort_values(["seed", "episode"]).reset_index(drop=True)
    return SB3Result(frame, models, [int(s) for s in seeds])


#: PPO's default search space (rl-baselines3-zoo's ``sample_ppo_params``, as data): gamma
#: is searched as 1 - gamma on a log scale and recorded as the ``gamma`` user attribute,
#: batch_size is capped at n_steps, net_arch is a labelled choice.
PPO_SEARCH_SPACE: dict[str, ParamSpec] = {
    "batch_size": ParamSpec(type="categorical", choices=[32, 64, 128, 256], at_most="n_steps"),
    "n_steps": ParamSpec(type="categorical", choices=[256, 512, 1024, 2048]),
    "one_minus_gamma": ParamSpec(
        type="float",
        low=1e-3,
        high=0.1,
        log=True,
        param="gamma",
        transform="one_minus",
        record=True,
    ),
    "learning_rate": ParamSpec(type="float", low=1e-5, high=1e-3, log=True),
    "ent_coef": ParamSpec(type="float", low=1e-8, high=0.1, log=True),
    "clip_range": ParamSpec(type="categorical", choices=[0.1, 0.2, 0.3]),
    "n_epochs": ParamSpec(type="categorical", choices=[5, 10, 20]),
    "gae_lambda": ParamSpec(type="categorical", choices=[0.9, 0.95, 0.98]),
    "net_arch": ParamSpec(
        type="categorical",
        choices=["small", "medium"],
        values={"small": (64, 64), "medium": (256, 256)},
    ),
}

#: SB3 DQN's default search space: the thesis's DQN ranges (chapter 4) of the fields SB3's
#: DQN shares with ours, and SB3's own exploration fraction.
SB3_DQN_SEARCH_SPACE: dict[str, ParamSpec] = {
    "lr": ParamSpec(type="float", low=5e-6, high=1e-4, log=True),
    "target_sync_steps": ParamSpec(type="int", low=40, high=100, step=5),
    "eps_start": ParamSpec(type="float", low=0.1, high=0.9),
    "eps_fraction": ParamSpec(type="float", low=0.1, high=0.9),
    "gamma": ParamSpec(type="float", low=0.9, high=0.99),
    "batch_size": ParamSpec(type="int", low=32, high=128),
}


__all__ = [
    "PPO_PRESETS",
    "PPO_SEARCH_SPACE",
    "SB3_ALGORITHMS",
    "SB3_DQN_SEARCH_SPACE",
    "EpisodeRecorder",
    "PPOConfig",
    "SB3DQNConfig",
    "SB3Result",
    "dqn_model",
    "episode_callback",
    "make_model",
    "ppo_model",
    "train_sb3",
]
