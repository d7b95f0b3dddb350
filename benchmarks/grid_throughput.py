"""EQLM grid throughput: agent-steps per second for cells batched B = 1, 8, 64 per process.

    python benchmarks/grid_throughput.py [--quick] [--json FILE]

Cells are Algorithm 3 agents on the Table 6.1 network (300-200-300, raw state, 27
actions; Glorot-initialised: the timing does not depend on the weights), in the disturbed
scenario, updating every 4 steps with k = 40, as ``studies/specs/eqlm-grid.toml`` runs them:
A0^+ by Eq. 6.5 (``init = "thesis"``), and the cells of one process sharing one pretrained
network (a grid task's cells are one pretraining run's). The agent memory has the
pretraining replay memory's 100,000 rows (20,000 with ``--quick``), the random memory 3,000.
Each rate is timed after 200 untimed steps (the memory features are then mostly computed;
filling them for one task is timed on its own, ``cache_fill_s``, and added to the
projection once per task). The projection of the full 512-cell grid (500 + 500 episodes
per cell) uses the best of those rates on both cores and the mean episode length measured
in the same run. At B = 8 and 64 a float32 P
(``EQLMConfig.precision``) runs turn about with float64 (medians of 3 pairs; ``--repeats``),
and its projection uses its own best rate.
"""

from __future__ import annotations

import statistics
import time
from typing import Any, Literal

import numpy as np
import torch
from _common import machine, parser, write_json

from agents.eqlm_agent import EQLMAgents, EQLMConfig, Memory, random_memory
from agents.qnet import init_params
from lander.config import make_config
from lander.vector import PoweredDescentVectorEnv

Precision = Literal["float64", "float32"]


SIZES = [7, 300, 200, 300, 27]
WARM_UP_STEPS = 200


def agents_for(
    batch: int, memories: tuple[Memory, Memory], precision: Precision = "float64"
) -> EQLMAgents:
    """``batch`` cells of one pretrained network (float32 P only with Eq. 2.32, which the
    float32 path needs)."""
    one = init_params(SIZES, [np.random.default_rng(7)])
    params = [p.repeat(batch, *([1] * (p.dim() - 1))) for p in one]
    target = [p.clone() for p in params]
    init: Literal["thesis", "regularised"] = "thesis" if precision == "float64" else "regularised"
    config = EQLMConfig(n_init=1000, precision=precision, init=init)
    agent_memory, random = memories
    return EQLMAgents.from_pretrained(
        params,
        target,
        config,
        agent_memory,
        random,
        agent_memory,
        init_seeds=list(range(batch)),
        update_seeds=list(range(batch)),
    )


def cache_fill_seconds(memories: tuple[Memory, Memory]) -> float:
    """Seconds to compute every row's features of both memories once (one task's cost);
    0 for code before the memory features (run at its checkout, for a baseline)."""
    try:
        from agents.eqlm_agent import MemoryFeatures
    except ImportError:
        return 0.0
    net = init_params(SIZES, [np.random.default_rng(7)])
    t0 = time.perf_counter()
    for memory in memories:
        MemoryFeatures(memory, net[:-2], net).take(np.arange(len(memory)))
    return time.perf_counter() - t0


def rate(
    batch: int, steps: int, memories: tuple[Memory, Memory], precision: Precision = "float64"
) -> tuple[float, float]:
    """(agent-steps/s, mean episode length) over ``steps`` batched steps."""
    env_config = make_config("disturbed", observation="raw")
    agents = agents_for(batch, memories, precision)
    env = PoweredDescentVectorEnv(batch, config=env_config)
    obs, _ = env.reset(seed=list(range(batch)))
    buffer: list[tuple[np.ndarray, ...]] = []
    lengths: list[int] = []
    t0 = time.perf_counter()
    for step in range(WARM_UP_STEPS + steps):
        if step == WARM_UP_STEPS:
            t0 = time.perf_counter()
        q = agents.q_values(obs[:, None, :])[:, 0]
        actions = q.argmax(axis=1)
        nxt, r, term, _, info = env.step(actions)
        buffer.append((obs, actions, r, info["final_obs"], term.astype(np.float64)))
        obs = nxt
        if len(buffer) == agents.config.n_step:
            agents.update(tuple(np.stack([b[j] for b in buffer], axis=1) for j in range(5)))
            buffer = []
        lengths.extend(
            info["terminal"]["episode_steps"][info["_terminal"]].tolist()
            if info["_terminal"].any()
            else []
        )
    elapsed = time.perf_counter() - t0
    return batch * steps / elapsed, float(np.mean(lengths)) if lengths else 500.0


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    torch.set_num_threads(1)
    memories = (random_memory(20_000 if args.quick else 100_000, seed=1), random_memory(3000, 0))
    steps = 200 if args.quick else 1000
    results: dict[str, Any] = {"machine": machine(), "steps": steps}
    lengths: list[float] = []
    rates: dict[tuple[str, int], float] = {}
    rates["float64", 1], length = rate(1, steps, memories)
    lengths.append(length)
    results["agent_steps_per_s_b1"] = rates["float64", 1]
    repeats = args.repeats or (1 if args.quick else 3)
    for batch in (8, 64):
        # float64 and float32 turn about, so that both see the same load.
        pairs = []
        for _ in range(repeats):
            r64, length = rate(batch, steps, memories)
            if not pairs:  # the same seeds fly the same episodes each time
                lengths.append(length)
            pairs.append((r64, rate(batch, steps, memories, "float32")[0]))
        rates["float64", batch] = statistics.median(a for a, _ in pairs)
        rates["float32", batch] = statistics.median(b for _, b in pairs)
        results[f"agent_steps_per_s_b{batch}"] = rates["float64", batch]
        results[f"agent_steps_per_s_b{batch}_f32"] = rates["float32", batch]
        results[f"f32_over_f64_b{batch}"] = statistics.median(b / a for a, b in pairs)
    mean_len = float(np.mean([x for x in lengths if x < 500] or [500.0]))
    total_steps = 512 * (500 + 500) * mean_len
    results["mean_episode_steps"] = mean_len
    fill = cache_fill_seconds(memories)
    results["cache_fill_s"] = fill
    for precision, suffix in (("float64", ""), ("float32", "_f32")):
        best = max((b for p, b in rates if p == precision), key=lambda b: rates[precision, b])
        results[f"best_batch{suffix}"] = best
        # Two processes (one per core) at the best batch size.
        tasks = 512 / best
        seconds = total_steps / rates[precision, best] + tasks * fill
        results[f"projected_grid_hours{suffix}"] = seconds / 2 / 3600
    write_json(args.json, results)


if __name__ == "__main__":
    main()
