"""DQN (ours, reward-optimised, 8 seeds batched) against SB3 PPO on the same scenario.

    python benchmarks/dqn_vs_ppo.py [--quick] [--seconds S] [--json FILE]

Each agent gets the same wall-clock budget on one core; PPO is then trained again for the
same number of environment steps as one DQN seed took. Learning speed (episodes and steps
reached, mean return of the last 100 episodes) and greedy test tables (500 episodes) are
reported side by side, as in thesis chapter 4 (Figure 4.9, Tables 4.4-4.5).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from _common import machine, parser, write_json

from agents.config import PRESET_ENVIRONMENTS, get_preset
from agents.dqn import DQNTrainer
from agents.evaluate import evaluate, greedy_policy
from agents.sb3_agents import PPO_PRESETS, EpisodeRecorder, episode_callback, make_model
from lander.config import make_config

SCENARIO, ENV_OVERRIDES = PRESET_ENVIRONMENTS["reward-optimised"]


def table_summary(frame: Any) -> dict[str, float]:
    out = {}
    for key in ("xy_position_m", "xy_velocity_mps", "z_velocity_mps", "fuel_kg"):
        out[f"mean_{key}"] = float(frame[key].mean())
        out[f"max_{key}"] = float(frame[key].max())
    out["success_rate"] = float(frame["success"].mean())
    out["landed_rate"] = float(frame["landed"].mean())
    return out


def run_dqn(seconds: float, test_episodes: int) -> dict[str, Any]:
    env = make_config(SCENARIO, **ENV_OVERRIDES)
    trainer = DQNTrainer(get_preset("reward-optimised"), env, list(range(8)), 10**6)
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        trainer.run(max_steps=200)
    elapsed = time.perf_counter() - t0
    res = trainer.result()
    ep = res.episodes
    seed0 = ep[ep.seed == 0]
    frames = [
        evaluate(greedy_policy(res.params, i), test_episodes, config=env, seed=i)[1]
        for i in range(8)
    ]
    import pandas as pd

    return {
        "seconds": elapsed,
        "seeds": 8,
        "episodes_per_seed": float(ep.groupby("seed").size().mean()),
        "env_steps_per_seed": float(ep.groupby("seed")["steps"].sum().mean()),
        "env_steps_per_s_per_seed": float(ep.groupby("seed")["steps"].sum().mean()) / elapsed,
        "mean_return_last100": float(
            ep.groupby("seed")["return"].apply(lambda r: r.iloc[-100:].mean()).mean()
        ),
        "seed0_steps": int(seed0["steps"].sum()),
        "test": table_summary(pd.concat(frames)),
    }


def run_ppo(seconds: float | None, steps: int | None, test_episodes: int) -> dict[str, Any]:
    env = make_config(SCENARIO, **ENV_OVERRIDES)
    model = make_model("ppo", PPO_PRESETS["ppo-default"], env, 0)
    recorder = EpisodeRecorder(0, 10**9)
    t0 = time.perf_counter()
    cb = episode_callback(recorder)
    if seconds is not None:
        budget = seconds

        def within() -> bool:
            return time.perf_counter() - t0 < budget

        original = recorder.__call__
        recorder_call = lambda infos: original(infos) and within()  # noqa: E731
        cb._on_step = lambda: recorder_call(cb.locals.get("infos", []))  # type: ignore[method-assign]
        model.learn(total_timesteps=10**9, callback=cb)
    else:
        model.learn(total_timesteps=int(steps or 0), callback=cb)
    elapsed = time.perf_counter() - t0
    import pandas as pd

    ep = pd.DataFrame(recorder.rows)

    def policy(obs: np.ndarray) -> np.ndarray:
        return np.asarray(model.predict(obs, deterministic=True)[0])

    _, frame = evaluate(policy, test_episodes, config=env, seed=0, continuous=True)
    return {
        "seconds": elapsed,
        "seeds": 1,
        "episodes_per_seed": float(len(ep)),
        "env_steps_per_seed": float(ep["steps"].sum()) if len(ep) else 0.0,
        "env_steps_per_s_per_seed": float(ep["steps"].sum()) / elapsed if len(ep) else 0.0,
        "mean_return_last100": float(ep["return"].iloc[-100:].mean()) if len(ep) else float("nan"),
        "test": table_summary(frame),
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    seconds = args.seconds or (30.0 if args.quick else 300.0)
    tests = 100 if args.quick else 500
    dqn = run_dqn(seconds, tests)
    ppo_time = run_ppo(seconds, None, tests)
    ppo_steps = run_ppo(None, dqn["seed0_steps"], tests)
    write_json(
        args.json,
        {
            "machine": machine(),
            "budget_s": seconds,
            "dqn": dqn,
            "ppo_same_wall_clock": ppo_time,
            "ppo_same_env_steps": ppo_steps,
        },
    )


if __name__ == "__main__":
    main()
