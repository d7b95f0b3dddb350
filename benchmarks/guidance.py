"""Convex guidance: time per solve, time per demonstration, and the 33 demonstrations.

    python benchmarks/guidance.py [--quick] [--json FILE]

Solve time is Clarabel's wall time per convex problem (100 nodes, DPP problem re-solved
with new Parameters); a demonstration includes the t_f search (coarse sweep + golden
section), the discretisation, the hindsight adjustment and the env rollouts.
"""

from __future__ import annotations

import statistics
import time

from _common import machine, parser, write_json

from lander.config import make_config
from lander.guidance import GuidanceConfig
from lander.guidance.demos import demo_initial_conditions, make_demonstration, make_demonstrations
from lander.guidance.search import problem_for


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    env = make_config("demonstrations")
    config = GuidanceConfig()
    problem_for(config)  # build the DPP problem once; its first solve compiles it
    if args.quick:
        ics = demo_initial_conditions()[::4]
        per_demo, solve_ms, fuels = [], [], []
        for r0, v0 in ics:
            t = time.perf_counter()
            rec = make_demonstration(r0, v0, env, config)
            per_demo.append(time.perf_counter() - t)
            traj = rec.trajectory  # type: ignore[union-attr]
            solve_ms.append(1e3 * traj.solve_time_s / traj.n_solves)
            fuels.append(traj.fuel_kg)
        results = {"demos": len(ics), "total_s": sum(per_demo)}
    else:
        repeats = args.repeats or 3
        totals, solve_ms, fuels, per_demo = [], [], [], []
        for _ in range(repeats):
            t = time.perf_counter()
            _, stats, records = make_demonstrations(env_config=env, guidance=config)
            totals.append(time.perf_counter() - t)
            solve_ms = [
                1e3 * r.trajectory.solve_time_s / r.trajectory.n_solves  # type: ignore[union-attr]
                for r in records
            ]
            fuels = stats["fuel_optimiser_kg"].tolist()
        per_demo = [statistics.median(totals) / 33]
        results = {"demos": 33, "total_s": statistics.median(totals), "total_runs_s": totals}
    results.update(
        {
            "machine": machine(),
            "median_solve_ms": statistics.median(solve_ms),
            "seconds_per_demo": statistics.median(per_demo),
            "mean_fuel_kg_thesis_form": statistics.mean(fuels),
        }
    )
    write_json(args.json, results)


if __name__ == "__main__":
    main()
