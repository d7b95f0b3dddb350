"""``lander demos``: make the demonstration file of Algorithm 2 and print its tables."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from cli.args import int_at_least, output_file
from cli.progress import progress_bar


def add_parser(sub: Any) -> None:
    p = sub.add_parser("demos", help="optimal-control demonstrations for DQN (Algorithm 2)")
    p.add_argument(
        "--out", type=output_file, default=Path("runs/demos.npz"), help="demonstration file"
    )
    p.add_argument(
        "--state",
        choices=["shaped", "raw"],
        default="shaped",
        help="observation type stored in the file; it must match the agent's (default: shaped)",
    )
    p.add_argument(
        "--tz-constraint",
        choices=["thesis", "lossless", "off"],
        default="thesis",
        help="vertical thrust limit: the thesis's Eq. 5.26, the physical form, or none "
        "(default: thesis; docs/guidance.md)",
    )
    p.add_argument(
        "--nodes", type=int_at_least(5), default=100, help="time steps of the optimiser (>= 5)"
    )
    p.add_argument(
        "--hindsight-horizon",
        choices=["t_f", "touchdown"],
        default="t_f",
        help="how long the discretised heuristic flies before the hindsight shifts: t_f "
        "(exactly round(t_f / dt) steps, Eq. 5.8-5.9; default) or touchdown (until the "
        "episode ends, the earlier behaviour)",
    )
    p.add_argument(
        "--t-f-slack",
        type=nonnegative_seconds,
        default=0.0,
        metavar="SECONDS",
        help="seconds added to the time of flight the search chooses (>= 0, default 0)",
    )
    p.add_argument("--stats", type=output_file, default=None, help="also write per-IC stats (CSV)")
    p.add_argument(
        "--fit-target-velocity",
        action="store_true",
        help="fit Eq. A.1's polynomial target velocity to the optimal trajectories",
    )
    p.add_argument(
        "--degrees",
        default=None,
        help="polynomial degree per axis for --fit-target-velocity: x,y,z, each >= 0 "
        "(default 2,3,2, Table A.1's)",
    )
    p.set_defaults(func=run)


def nonnegative_seconds(text: str) -> float:
    """A finite number of seconds >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text} is not allowed; it must be a finite number >= 0")
    return value


def parse_degrees(text: str) -> list[int]:
    """``"2,3,2"``: three polynomial degrees >= 0, one per axis."""
    try:
        degrees = [int(d) for d in text.split(",")]
    except ValueError:
        degrees = []
    if len(degrees) != 3 or min(degrees) < 0:
        raise ValueError(f"--degrees {text!r}: expected three integers >= 0 like 2,3,2")
    return degrees


def run(args: argparse.Namespace) -> int:
    from lander.config import make_config
    from lander.demo_file import save_demonstrations
    from lander.guidance import GuidanceConfig
    from lander.guidance.demos import make_demonstrations, statistics_tables

    if args.degrees is not None and not args.fit_target_velocity:
        raise ValueError(
            f"--degrees {args.degrees}: it sets the fit of --fit-target-velocity; allowed: "
            "--fit-target-velocity --degrees X,Y,Z, or no --degrees"
        )
    degrees = parse_degrees(args.degrees or "2,3,2")  # checked before any work
    env = make_config("demonstrations", observation=args.state)
    guidance = GuidanceConfig(
        gs_lim_deg=env.gs_lim_deg,
        tz_max_n=env.tz_max_n,
        tz_constraint=args.tz_constraint,
        n_nodes=args.nodes,
        hindsight_horizon=args.hindsight_horizon,
        t_f_slack_s=args.t_f_slack,
    )
    bar = progress_bar(total=33, unit="demo", desc="demonstrations")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    demos, stats, records = make_demonstrations(args.state, guidance, env, progress)
    bar.close()
    path = save_demonstrations(args.out, demos, env, extra={"guidance": guidance.to_dict()})
    if args.stats is not None:
        stats.to_csv(args.stats, index=False)
    print(statistics_tables(stats, guidance, env.gs_lim_deg))
    if args.fit_target_velocity:
        from lander.guidance.fit import coefficients_table, fit_from_trajectories
        from lander.guidance.problem import Trajectory

        trajectories = [r if isinstance(r, Trajectory) else r.trajectory for r in records]
        fitted = fit_from_trajectories(trajectories, degrees)
        print("\nTarget velocity (Eq. A.1) fitted to the optimal trajectories:\n")
        print(coefficients_table(fitted))
        print(f"\nenv override: target_velocity_coeffs = {[list(c) for c in fitted]}")
    print(
        f"\n{len(demos)} transitions from {int((stats['status'] == 'optimal').sum())} "
        f"trajectories written to {path}"
    )
    return 0
