"""The ``lander`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from studies.errors import StudyError


def _cmd_rollout(args: argparse.Namespace) -> int:
    from lander.rollout import random_rollout
    from lander.stats import terminal_table_markdown

    frame = random_rollout(args.episodes, scenario=args.scenario, seed=args.seed)
    print(f"Random policy, scenario {args.scenario!r}, {args.episodes} episodes:\n")
    print(terminal_table_markdown(frame))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lander", description="Sweeps and studies of RL agents for Mars powered descent."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    from lander.config import SCENARIOS

    p = sub.add_parser("rollout", help="fly random-policy episodes, print the terminal table")
    p.add_argument("--episodes", type=int, default=200, help="episodes to fly")
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="nominal")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_rollout)

    from studies import demos_cmd, report_cmd, sweep_cmd, train_cmd

    train_cmd.add_parser(sub)
    demos_cmd.add_parser(sub)
    report_cmd.add_parsers(sub)
    sweep_cmd.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError, KeyError, StudyError) as exc:
        print(f"lander {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
