"""Training throughput of our batched DQN (K = 1 and K = 8 seeds) and of SB3's DQN.

    python benchmarks/dqn_throughput.py [--quick] [--repeats N] [--json FILE]

Same environment (nominal, shaped state, 11 kN lateral thrust) and hyperparameters
(reward-optimised: 3 tanh layers [150, 65, 165], k = 104, one update per step, RMSprop) for
both; one torch thread, so one core. Learning has started before timing begins.

The contenders take turns: each repeat times ours at K = 1, ours at K = 8 and SB3 one
after the other, so that a busy machine slows all three alike, and the ratios are the
medians of each repeat's own ratios. Rates are given in wall-clock time and in the CPU
time of the training thread (``time.thread_time``, which waiting for a core does not
inflate).

The same run measures the FLOP peak of one core: the better of a 2048 x 2048 float32 GEMM
by numpy (OpenBLAS) and by torch (MKL), at the arithmetic level in force, one thread. A
seed-step's FLOPs are counted from the layer sizes (two per multiply-add: the online and
target forward passes over k rows, the weight and input gradients, the acting pass over one
row), and ``cpu_k8_fraction_of_peak`` is the K = 8 step's rate in those FLOPs over the peak.
"""

from __future__ import annotations

import itertools
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from _common import machine, parser, write_json

from agents.config import PRESET_ENVIRONMENTS, get_preset
from agents.dqn import DQNTrainer
from agents.sb3_agents import SB3DQNConfig, make_model
from lander.config import make_config

PRESET = "reward-optimised"
WARM_UP_STEPS = 200  # past k = 104, so that every timed step updates


def _scenario() -> tuple[str, dict[str, Any]]:
    scenario, overrides = PRESET_ENVIRONMENTS[PRESET]
    return scenario, overrides


def _trainer(k: int) -> DQNTrainer:
    scenario, overrides = _scenario()
    trainer = DQNTrainer(
        get_preset(PRESET), make_config(scenario, **overrides), list(range(k)), n_episodes=10**6
    )
    trainer.run(max_steps=WARM_UP_STEPS)
    return trainer


def flops_per_seed_step(sizes: list[int], k: int) -> int:
    """FLOPs (2 per multiply-add) of one seed's environment step with its update: acting
    (one row), the online and target forward passes over the k minibatch rows, the weight
    gradient of every layer and the input gradient of every layer but the first."""
    macs = [a * b for a, b in itertools.pairwise(sizes)]
    forward = sum(macs)
    return 2 * (forward * (1 + 2 * k) + k * sum(macs) + k * sum(macs[1:]))


def peak_gflops(n: int = 2048, repeats: int = 5) -> dict[str, float]:
    """One core's float32 GEMM rate (GFLOP/s), numpy's and torch's, best of ``repeats``."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    out = torch.empty(n, n)
    runs: dict[str, Callable[[], object]] = {
        "numpy": lambda: np.matmul(a.numpy(), b.numpy(), out=out.numpy()),
        "torch": lambda: torch.mm(a, b, out=out),
    }
    rates = {}
    for name, run in runs.items():
        run()
        best = min(_seconds(run) for _ in range(repeats))
        rates[name] = 2 * n**3 / best / 1e9
    return rates


def _seconds(run: Callable[[], object]) -> float:
    t0 = time.thread_time()
    run()
    return time.thread_time() - t0


def ours(k: int, steps: int, repeats: int) -> float:
    """Median environment steps per second per seed (wall clock)."""
    trainer = _trainer(k)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        trainer.run(max_steps=steps)
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def _sb3_learner() -> Callable[[int], None]:
    """SB3's DQN with the same hyperparameters (agents.sb3_agents.SB3DQNConfig.from_dqn)."""
    scenario, overrides = PRESET_ENVIRONMENTS[PRESET]
    config = SB3DQNConfig.from_dqn(get_preset(PRESET))
    model = make_model("dqn", config, make_config(scenario, **overrides), seed=0)
    model.learn(total_timesteps=WARM_UP_STEPS)
    return lambda steps: model.learn(total_timesteps=steps, reset_num_timesteps=False)


def _timed(run: Callable[[int], object], steps: int) -> tuple[float, float]:
    """(wall-clock, thread CPU) environment steps per second of ``run(steps)``."""
    wall, cpu = time.perf_counter(), time.thread_time()
    run(steps)
    return steps / (time.perf_counter() - wall), steps / (time.thread_time() - cpu)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    torch.set_num_threads(1)
    repeats = args.repeats or (3 if args.quick else 5)
    steps = 400 if args.quick else 2000
    k1, k8 = _trainer(1), _trainer(8)
    contenders: dict[str, Callable[[int], object]] = {
        "k1": lambda n: k1.run(max_steps=n),
        "k8": lambda n: k8.run(max_steps=n),
        "sb3": _sb3_learner(),
    }
    wall: dict[str, list[float]] = {name: [] for name in contenders}
    cpu: dict[str, list[float]] = {name: [] for name in contenders}
    for _ in range(repeats):
        for name, run in contenders.items():
            w, c = _timed(run, steps)
            wall[name].append(w)
            cpu[name].append(c)

    def ratio(rates: dict[str, list[float]], name: str, k: int) -> float:
        return statistics.median(k * a / b for a, b in zip(rates[name], rates["sb3"], strict=True))

    med = {name: statistics.median(rates) for name, rates in wall.items()}
    peak = peak_gflops()
    scenario, overrides = _scenario()
    env_config = make_config(scenario, **overrides)
    sizes = [env_config.obs_dim, *get_preset(PRESET).hidden, k8.n_actions]
    flops = flops_per_seed_step(sizes, get_preset(PRESET).batch_size)
    k8_gflops = 8 * statistics.median(cpu["k8"]) * flops / 1e9
    write_json(
        args.json,
        {
            "machine": machine(),
            "repeats": repeats,
            "steps_per_repeat": steps,
            "ours_k1_steps_per_s_per_seed": med["k1"],
            "ours_k8_steps_per_s_per_seed": med["k8"],
            "ours_k8_seed_steps_per_s_total": 8 * med["k8"],
            "sb3_steps_per_s": med["sb3"],
            "ratio_k1_vs_sb3": ratio(wall, "k1", 1),
            "ratio_k8_vs_sb3": ratio(wall, "k8", 8),
            "ratio_k8_per_seed_vs_sb3": ratio(wall, "k8", 1),
            "cpu_ours_k1_steps_per_s_per_seed": statistics.median(cpu["k1"]),
            "cpu_ours_k8_steps_per_s_per_seed": statistics.median(cpu["k8"]),
            "cpu_sb3_steps_per_s": statistics.median(cpu["sb3"]),
            "cpu_ratio_k1_vs_sb3": ratio(cpu, "k1", 1),
            "cpu_ratio_k8_vs_sb3": ratio(cpu, "k8", 8),
            "cpu_ratio_k8_vs_k1_per_seed": statistics.median(
                8 * a / b for a, b in zip(cpu["k8"], cpu["k1"], strict=True)
            ),
            "flops_per_seed_step": flops,
            "peak_gflops_numpy": peak["numpy"],
            "peak_gflops_torch": peak["torch"],
            "cpu_k8_gflops": k8_gflops,
            "cpu_k8_fraction_of_peak": k8_gflops / max(peak.values()),
            "ratio_k8_vs_sb3_each_repeat": [
                8 * a / b for a, b in zip(wall["k8"], wall["sb3"], strict=True)
            ],
        },
    )


if __name__ == "__main__":
    main()
