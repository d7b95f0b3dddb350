"""``lander demos``: make the demonstration file of Algorithm 2 and print its tables."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from tqdm import tqdm


def add_parser(sub: Any) -> None:
    p = sub.add_parser("demos", help="optimal-control demonstrations for DQN (Algorithm 2)")
    p.add_argument("--out", type=Path, default=Path("runs/demos.npz"))
    p.add_argument("--state", choices=["shaped", "raw"], default="shaped")
    p.add_argument("--tz-constraint", choices=["thesis", "lossless", "off"], default="thesis")
    p.add_argument("--nodes", type=int, default=100, help="time steps of the optimiser")
    p.add_argument("--stats", type=Path, default=None, help="also write per-IC stats (CSV)")
    p.add_argument(
        "--fit-target-velocity",
        action="store_true",
        help="fit Eq. A.1's polynomial target velocity to the optimal trajectories",
    )
    p.add_argument("--degrees", default="2,3,2", help="polynomial degree per axis: x,y,z")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lander.config import make_config
    from lander.demo_file import save_demonstrations
    from lander.guidance import GuidanceConfig
    from lander.guidance.demos import make_demonstrations, statistics_tables

    env = make_config("demonstrations", observation=args.state)
    guidance = GuidanceConfig(
        gs_lim_deg=env.gs_lim_deg,
        tz_max_n=env.tz_max_n,
        tz_constraint=args.tz_constraint,
        n_nodes=args.nodes,
    )
    bar = tqdm(total=33, unit="demo", desc="demonstrations")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    demos, stats, records = make_demonstrations(args.state, guidance, env, progress)
    bar.close()
    path = save_demonstrations(
        args.out, demos, env, extra={"guidance": dataclasses.asdict(guidance)}
    )
    if args.stats is not None:
        stats.to_csv(args.stats, index=False)
    print(statistics_tables(stats))
    if args.fit_target_velocity:
        from lander.guidance.fit import coefficients_table, fit_from_trajectories
        from lander.guidance.problem import Trajectory

        trajectories = [r if isinstance(r, Trajectory) else r.trajectory for r in records]
        try:
            degrees = [int(d) for d in args.degrees.split(",")]
        except ValueError:
            raise ValueError(
                f"--degrees {args.degrees!r}: expected three integers like 2,3,2"
            ) from None
        fitted = fit_from_trajectories(trajectories, degrees)
        print("\nTarget velocity (Eq. A.1) fitted to the optimal trajectories:\n")
        print(coefficients_table(fitted))
        print(f"\nenv override: target_velocity_coeffs = {[list(c) for c in fitted]}")
    print(
        f"\n{len(demos)} transitions from {int((stats['status'] == 'optimal').sum())} "
        f"trajectories written to {path}"
    )
    return 0
