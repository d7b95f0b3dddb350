"""Environment steps per second: the single env and the vectorised env at several B.

    python benchmarks/env_throughput.py [--quick] [--json FILE]

Runs on one core (numpy is single-threaded for these operations). Random discrete actions
are drawn in advance so that only the environment is timed; autoresets are included.
"""

from __future__ import annotations

import numpy as np
from _common import machine, median_rate, parser, write_json

from lander import PoweredDescentEnv, PoweredDescentVectorEnv


def single_env_rate(steps: int, repeats: int, scenario: str) -> float:
    env = PoweredDescentEnv(scenario=scenario)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(27, size=steps).tolist()

    def run() -> int:
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return steps

    return median_rate(run, repeats)


def vector_env_rate(batch: int, batch_steps: int, repeats: int, scenario: str) -> float:
    env = PoweredDescentVectorEnv(batch, scenario=scenario)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(27, size=(batch_steps, batch))

    def run() -> int:
        for a in actions:
            env.step(a)
        return batch_steps * batch

    return median_rate(run, repeats)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    repeats = args.repeats or (3 if args.quick else 7)
    single_steps = 5_000 if args.quick else 20_000
    results: dict[str, object] = {"machine": machine(), "repeats": repeats}
    for scenario in ("nominal", "disturbed"):
        suffix = "" if scenario == "nominal" else "_disturbed"
        results[f"single_steps_per_s{suffix}"] = single_env_rate(single_steps, repeats, scenario)
        for batch in (1, 8, 64, 512):
            batch_steps = max(50, (20_000 if not args.quick else 5_000) // batch)
            batch_steps = min(batch_steps, 2_000)
            rate = vector_env_rate(batch, batch_steps, repeats, scenario)
            results[f"vector_steps_per_s_{batch}{suffix}"] = rate
        if args.quick:
            break
    results["vector_512_vs_single"] = (
        results["vector_steps_per_s_512"] / results["single_steps_per_s"]  # type: ignore[operator]
    )
    write_json(args.json, results)


if __name__ == "__main__":
    main()
