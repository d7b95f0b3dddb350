"""Populations (issue 17): P trials x 8 seeds as one batched DQN program, in seed-steps/s.

    python benchmarks/population.py [--quick] [--json FILE] [--repeats N] [--steps N]
        [--device cuda|mps|cpu] [--populations 1,16,64,256] [--no-cpu-comparison]

CPU comparison (one torch thread): 16 trials x 8 seeds trained as one population against
the same 16 trials run as today (16 DQNTrainers, K = 8 each, one after the other), twice:

- ``ch4``: trials drawn from the chapter-4 search space (agents.config.DQN_SEARCH_SPACE,
  the ranges of studies/specs/ch4-*.toml), every network padded to the space's upper
  bounds (300, 300, 300; 128 transitions per update): ``layout="padded"``;
- ``fixed``: the same draws with the reward-optimised layer sizes (150, 65, 165), so every
  trial has one shape: ``layout="grouped"`` (no padded units).

Both are timed while every seed learns (past the largest minibatch), so the figure is the
per-step cost; a further run to the end of a few episodes measures how many seed-steps a
fixed-shape program would spend on members that have already finished (the waste).

Accelerator part (when ``--device`` names one, or CUDA is available): member-steps/s of
P chapter-4 trials x 8 seeds for each P of ``--populations``, padded, fixed shapes, and in
the same run one CPU core's K = 8 DQNTrainer figure (reward-optimised) for the ratio.
``--device cpu --populations 1,4`` runs that part on the CPU as a test of the script.
``--quick`` times the grouped comparison only (and the accelerator part, if any).

The replay memories hold 10,000 transitions per seed here (the studies' 100,000 changes
where transitions are read, not the arithmetic of a step).
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
import torch
from _common import machine, parser, write_json

from agents.config import DQN_SEARCH_SPACE, PRESET_ENVIRONMENTS, DQNConfig, get_preset
from agents.dqn import DQNTrainer
from agents.population import Layout, Member, PopulationBounds, PopulationTrainer
from agents.search_space import ParamSpec
from lander.config import EnvConfig, make_config

PRESET = "reward-optimised"
CAPACITY = 10_000
SEEDS = tuple(range(8))
P_CPU = 16


def environment() -> EnvConfig:
    scenario, overrides = PRESET_ENVIRONMENTS[PRESET]
    return make_config(scenario, **overrides)


def base_config() -> DQNConfig:
    return get_preset(PRESET, replay_capacity=CAPACITY)


def draw(p: ParamSpec, rng: np.random.Generator) -> Any:
    """One value of a search-space entry, uniform on its (log) scale and step grid."""
    if p.type == "categorical":
        assert p.choices is not None
        return p.agent_value(p.choices[int(rng.integers(len(p.choices)))])
    assert p.low is not None and p.high is not None
    if p.type == "int":
        step = int(p.step or 1)
        return int(p.low) + step * int(rng.integers((int(p.high) - int(p.low)) // step + 1))
    if p.log:
        return p.agent_value(float(np.exp(rng.uniform(np.log(p.low), np.log(p.high)))))
    return p.agent_value(float(rng.uniform(p.low, p.high)))


def sample_trials(n: int, seed: int, fixed_layers: bool) -> list[DQNConfig]:
    """``n`` chapter-4 trials (random search's draws); ``fixed_layers`` keeps the preset's."""
    rng = np.random.default_rng(seed)
    base, out = base_config(), []
    for _ in range(n):
        params = {name: draw(p, rng) for name, p in DQN_SEARCH_SPACE.items()}
        hidden = tuple(params.pop(f"hidden_{i}") for i in (1, 2, 3))
        out.append(base.replace(**params, hidden=base.hidden if fixed_layers else hidden))
    return out


def ch4_bounds() -> PopulationBounds:
    return PopulationBounds.from_search_space(DQN_SEARCH_SPACE, base_config())


def warm_up(trainer: PopulationTrainer | DQNTrainer, configs: list[DQNConfig]) -> None:
    """Run past the largest minibatch, so that every timed step updates every seed."""
    trainer.run(max_steps=max(c.batch_size for c in configs) + 1)


def time_population(trainer: PopulationTrainer, steps: int) -> float:
    """Seed-steps per second of ``steps`` further steps."""
    slots = len(trainer.slots)
    t0 = time.perf_counter()
    trainer.run(max_steps=steps)
    return slots * steps / (time.perf_counter() - t0)


def time_separate(trainers: list[DQNTrainer], steps: int) -> float:
    """Seed-steps per second of ``steps`` further steps of each trainer, one after another."""
    t0 = time.perf_counter()
    for t in trainers:
        t.run(max_steps=steps)
    return sum(len(t.seeds) for t in trainers) * steps / (time.perf_counter() - t0)


def compare_on_cpu(fixed_layers: bool, steps: int, repeats: int) -> dict[str, float]:
    """Population against separate trainers, same trials, medians of interleaved repeats."""
    env = environment()
    configs = sample_trials(P_CPU, seed=0, fixed_layers=fixed_layers)
    layout: Layout = "grouped" if fixed_layers else "padded"
    population = PopulationTrainer(
        [Member(c, SEEDS) for c in configs],
        env,
        n_episodes=10**6,
        bounds=ch4_bounds(),
        layout=layout,
    )
    separate = [DQNTrainer(c, env, list(SEEDS), n_episodes=10**6) for c in configs]
    warm_up(population, configs)
    for t, c in zip(separate, configs, strict=True):
        warm_up(t, [c])
    pop_rates, sep_rates, ratios = [], [], []
    for _ in range(repeats):
        pop_rates.append(time_population(population, steps))
        sep_rates.append(time_separate(separate, steps))
        ratios.append(pop_rates[-1] / sep_rates[-1])
    return {
        "population_seed_steps_per_s": statistics.median(pop_rates),
        "separate_seed_steps_per_s": statistics.median(sep_rates),
        "ratio": statistics.median(ratios),
    }


def waste_of_a_run(episodes: int) -> dict[str, float]:
    """The fixed-layer population trained to the end of ``episodes`` episodes per seed."""
    env = environment()
    members = [Member(c, SEEDS) for c in sample_trials(P_CPU, seed=0, fixed_layers=True)]
    trainer = PopulationTrainer(members, env, episodes, layout="grouped")
    t0 = time.perf_counter()
    trainer.run()
    seconds = time.perf_counter() - t0
    w = trainer.waste()
    return {
        "episodes": episodes,
        "steps": trainer.global_step,
        "seconds": seconds,
        "waste_fraction_after_member_finished": w.fraction,
        "fraction_after_seed_finished": w.after_seed_finished / w.seed_steps,
        "fraction_computed": w.computed / w.seed_steps,
    }


def cpu_core_k8(steps: int, repeats: int) -> float:
    """One CPU core's K = 8 DQNTrainer, reward-optimised: seed-steps per second."""
    torch.set_num_threads(1)
    trainer = DQNTrainer(base_config(), environment(), list(SEEDS), n_episodes=10**6)
    warm_up(trainer, [base_config()])
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        trainer.run(max_steps=steps)
        rates.append(len(SEEDS) * steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def on_device(device: str, populations: list[int], steps: int, repeats: int) -> dict[str, Any]:
    """Member-steps/s of P padded chapter-4 trials x 8 seeds on ``device``, per P."""
    env, out = environment(), {}
    for p in populations:
        configs = sample_trials(p, seed=1, fixed_layers=False)
        trainer = PopulationTrainer(
            [Member(c, SEEDS) for c in configs],
            env,
            n_episodes=10**6,
            bounds=ch4_bounds(),
            device=device,
        )
        warm_up(trainer, configs)
        rates = [time_population(trainer, steps) for _ in range(repeats)]
        out[str(p)] = statistics.median(rates)
        print(f"P = {p}: {out[str(p)]:,.0f} member-steps/s on {device}", flush=True)
        del trainer
    return out


def default_device() -> str | None:
    return "cuda" if torch.cuda.is_available() else None


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=None, help="timed steps per repeat (CPU)")
    p.add_argument("--device", default=default_device(), help="accelerator part's device")
    p.add_argument("--populations", default="1,16,64,256", help="P values of that part")
    p.add_argument("--no-cpu-comparison", action="store_true", help="only the accelerator part")
    args = p.parse_args()
    torch.set_num_threads(1)
    repeats = args.repeats or 3
    fixed_steps = args.steps or (15 if args.quick else 50)
    padded_steps = max(fixed_steps // 5, 3)  # padded networks cost about 5x per step
    results: dict[str, Any] = {"machine": machine(), "repeats": repeats, "p_cpu": P_CPU}
    if not args.no_cpu_comparison:
        grouped = compare_on_cpu(fixed_layers=True, steps=fixed_steps, repeats=repeats)
        results["cpu_grouped_fixed_layers"] = {**grouped, "steps_per_repeat": fixed_steps}
        results["cpu_population_vs_separate"] = grouped["ratio"]
        if not args.quick:  # the padded programs are slow on a CPU
            padded = compare_on_cpu(fixed_layers=False, steps=padded_steps, repeats=repeats)
            results["cpu_padded_ch4"] = {**padded, "steps_per_repeat": padded_steps}
            results["cpu_population_vs_separate_padded"] = padded["ratio"]
            results["waste"] = waste_of_a_run(episodes=2)
    if args.device is not None:
        populations = [int(x) for x in args.populations.split(",")]
        device_steps = 5 if args.quick else 20
        core = cpu_core_k8(fixed_steps, repeats)
        rates = on_device(args.device, populations, device_steps, repeats)
        results["device"] = {
            "device": args.device,
            "name": torch.cuda.get_device_name() if args.device.startswith("cuda") else None,
            "member_steps_per_s": rates,
            "cpu_core_k8_seed_steps_per_s": core,
            "ratio_to_cpu_core": {k: v / core for k, v in rates.items()},
            "steps_per_repeat": device_steps,
        }
        if args.device.startswith("cuda") and "256" in rates:
            results["gpu_member_steps_per_s_p256"] = rates["256"]
    write_json(args.json, results)


if __name__ == "__main__":
    main()
