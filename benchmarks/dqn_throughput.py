"""Training throughput of our batched DQN (K = 1 and K = 8 seeds) and of SB3's DQN.

    python benchmarks/dqn_throughput.py [--quick] [--json FILE]

Same environment (nominal, shaped state, 11 kN lateral thrust) and hyperparameters
(reward-optimised: 3 tanh layers [150, 65, 165], k = 104, one update per step, RMSprop) for
both; one torch thread, so one core. Learning has started before timing begins.
"""

from __future__ import annotations

import time

import torch
from _common import machine, median_learn_rate, parser, write_json

from agents.config import PRESET_ENVIRONMENTS, get_preset
from agents.dqn import DQNTrainer
from agents.sb3_agents import SB3DQNConfig, make_model
from lander.config import make_config

PRESET = "reward-optimised"


def ours(k: int, steps: int, repeats: int) -> float:
    """Median environment steps per second per seed."""
    scenario, overrides = PRESET_ENVIRONMENTS[PRESET]
    trainer = DQNTrainer(
        get_preset(PRESET), make_config(scenario, **overrides), list(range(k)), n_episodes=10**6
    )
    trainer.run(max_steps=200)  # fill past k = 104 so every timed step updates
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        trainer.run(max_steps=steps)
        rates.append(steps / (time.perf_counter() - t0))
    return sorted(rates)[len(rates) // 2]


def sb3(steps: int, repeats: int) -> float:
    """SB3's DQN with the same hyperparameters (agents.sb3_agents.SB3DQNConfig.from_dqn)."""
    scenario, overrides = PRESET_ENVIRONMENTS[PRESET]
    config = SB3DQNConfig.from_dqn(get_preset(PRESET))
    model = make_model("dqn", config, make_config(scenario, **overrides), seed=0)
    model.learn(total_timesteps=200)
    return median_learn_rate(model, steps, repeats)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    torch.set_num_threads(1)
    repeats = args.repeats or (3 if args.quick else 5)
    steps = 400 if args.quick else 2000
    k1 = ours(1, steps, repeats)
    k8 = ours(8, steps, repeats)
    base = sb3(steps, repeats)
    write_json(
        args.json,
        {
            "machine": machine(),
            "repeats": repeats,
            "steps_per_repeat": steps,
            "ours_k1_steps_per_s_per_seed": k1,
            "ours_k8_steps_per_s_per_seed": k8,
            "ours_k8_seed_steps_per_s_total": 8 * k8,
            "sb3_steps_per_s": base,
            "ratio_k1_vs_sb3": k1 / base,
            "ratio_k8_vs_sb3": 8 * k8 / base,
            "ratio_k8_per_seed_vs_sb3": k8 / base,
        },
    )


if __name__ == "__main__":
    main()
