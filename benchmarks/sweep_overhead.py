"""Per-trial overhead of the study engine (Ray + Optuna + MLflow) and the two-trial speed-up.

    python benchmarks/sweep_overhead.py [--quick] [--json FILE]

Overhead: a sweep of N tiny trials (one in flight) against the same N trainings of the same
seeds called directly in this process; the difference per trial is what the engine costs.
Ray starts once before timing, and one warm-up trial loads the worker processes.
Speed-up: the same sweep of heavier trials with two trials in flight versus one, on the
2 cores. Each figure is the median over --repeats runs.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import ray
from _common import machine, parser, start_local_ray, write_json

from agents.dqn import train
from studies.engine import SweepOptions, run_sweep
from studies.spec import parse_spec


def tiny_spec(name: str, n_trials: int, episodes: int, in_flight: int) -> Any:
    return parse_spec(
        {
            "name": name,
            "kind": "tpe",
            "seeds": 2,
            "episodes": episodes,
            "loss": "area",
            "n_trials": n_trials,
            "agent": {
                "preset": "untuned",
                "overrides": {"hidden": [16, 16], "batch_size": 16, "replay_capacity": 2000},
            },
            "search_space": {"lr": {"type": "float", "low": 1e-4, "high": 1e-3, "log": True}},
            "bootstrap": {"n_resamples": 1000},
            "parallel": {"trials_in_flight": in_flight, "seeds_per_task": 2},
        }
    )


def sweep_seconds(root: Path, name: str, n: int, episodes: int, in_flight: int) -> float:
    spec = tiny_spec(name, n, episodes, in_flight)
    t0 = time.perf_counter()
    run_sweep(spec, SweepOptions(root=root))
    return time.perf_counter() - t0


def direct_seconds(n: int, episodes: int) -> float:
    spec = tiny_spec("direct", n, episodes, 1)
    agent, env = spec.configs({"lr": 3e-4})
    t0 = time.perf_counter()
    for _ in range(n):
        train(agent, env, spec.seed_list, episodes)
    return time.perf_counter() - t0


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    repeats = args.repeats or (1 if args.quick else 3)
    n, episodes = (4, 3) if args.quick else (8, 3)
    heavy_n, heavy_episodes = (4, 15) if args.quick else (6, 40)
    start_local_ray(2)
    overheads, speedups = [], []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        sweep_seconds(root, "warmup", 2, 2, 2)
        for r in range(repeats):
            swept = sweep_seconds(root, f"overhead-{r}", n, episodes, 1)
            direct = direct_seconds(n, episodes)
            overheads.append((swept - direct) / n)
            one = sweep_seconds(root, f"serial-{r}", heavy_n, heavy_episodes, 1)
            two = sweep_seconds(root, f"parallel-{r}", heavy_n, heavy_episodes, 2)
            speedups.append(one / two)
    ray.shutdown()
    write_json(
        args.json,
        {
            "machine": machine(),
            "repeats": repeats,
            "tiny_trials": n,
            "overhead_s_per_trial": statistics.median(overheads),
            "two_trial_speedup": statistics.median(speedups),
            "overhead_runs": overheads,
            "speedup_runs": speedups,
        },
    )


if __name__ == "__main__":
    main()
