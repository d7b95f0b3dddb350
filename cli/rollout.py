"""``lander rollout``: fly random-policy episodes and print the terminal table."""

from __future__ import annotations

import argparse
from typing import Any

from cli.args import nonnegative_int, positive_int
from lander.config import SCENARIOS


def add_parser(sub: Any) -> None:
    p = sub.add_parser("rollout", help="fly random-policy episodes, print the terminal table")
    p.add_argument("--episodes", type=positive_int, default=200, help="episodes to fly")
    p.add_argument(
        "--scenario", choices=sorted(SCENARIOS), default="nominal", help="(default: nominal)"
    )
    p.add_argument(
        "--seed", type=nonnegative_int, default=0, help="first episode's seed (default 0)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lander.rollout import random_rollout
    from lander.stats import terminal_table_markdown

    frame = random_rollout(args.episodes, scenario=args.scenario, seed=args.seed)
    print(f"Random policy, scenario {args.scenario!r}, {args.episodes} episodes:\n")
    print(terminal_table_markdown(frame))
    return 0
