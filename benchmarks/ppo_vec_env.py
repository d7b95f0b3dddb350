"""PPO training throughput: SB3's DummyVecEnv of single envs against our vector env.

    python benchmarks/ppo_vec_env.py [--quick] [--json FILE]

Same PPO (SB3 defaults, n_steps = 2048 per env), the nominal env with continuous thrust,
one torch thread; env steps per second for B = 1 and B = 8 environments per seed.
"""

from __future__ import annotations

import torch
from _common import machine, median_learn_rate, parser, write_json
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.sb3_vec import LanderVecEnv
from lander import PoweredDescentEnv
from lander.config import make_config


def rate(vec: object, steps: int, repeats: int) -> float:
    model = PPO("MlpPolicy", vec, n_steps=512, batch_size=64, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=512 * vec.num_envs)  # type: ignore[attr-defined]
    return median_learn_rate(model, steps, repeats)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    torch.set_num_threads(1)
    repeats = args.repeats or (1 if args.quick else 3)
    config = make_config("nominal")
    results: dict[str, object] = {"machine": machine(), "repeats": repeats}
    for b in (1, 8):
        steps = (4096 if args.quick else 16384) * max(1, b // 4)
        dummy = DummyVecEnv(
            [lambda i=i: PoweredDescentEnv(config=config, continuous=True) for i in range(b)]
        )
        dummy.seed(0)
        ours = LanderVecEnv(config, list(range(b)))
        results[f"sb3_dummy_b{b}_steps_per_s"] = rate(dummy, steps, repeats)
        results[f"lander_vec_b{b}_steps_per_s"] = rate(ours, steps, repeats)
        results[f"ratio_b{b}"] = (
            results[f"lander_vec_b{b}_steps_per_s"]  # type: ignore[operator]
            / results[f"sb3_dummy_b{b}_steps_per_s"]
        )
    write_json(args.json, results)


if __name__ == "__main__":
    main()
