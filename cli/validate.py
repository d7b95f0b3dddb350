"""``lander validate``: train a finished study's K best trials again on held-out seeds.

The study's best trial was chosen by its tuning loss, which is optimistic by selection;
the loss on fresh seeds is the number to quote (issue #16). Every input is checked before
anything is written (an unknown study, held-out seeds that overlap the tuning seeds, a
study without complete trials, a K larger than its complete trials: one line, exit 2).
The validations run on the study engine (a local Ray or ``--ray-address``), are recorded
in the study's MLflow experiment, and a rerun of the same command trains only what is not
recorded yet. The table is printed as markdown, stored on a summary run, and written to
``--out`` if given.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from cli import options
from cli.args import (
    check_seed_ranges,
    int_at_least,
    markdown_file,
    nonnegative_int,
    positive_int,
)
from cli.sweep import Bars
from lander.vocabulary import VALIDATION_TABLE_FILE
from studies.engine.signals import stop_status
from studies.stores import check_ray_address, default_storage


def seed_range(text: str) -> list[int]:
    """``A-B``: the seeds A to B (integers, 0 <= A <= B), e.g. ``100-107``; ``A`` alone is
    one seed."""
    first, sep, last = text.strip().partition("-")
    if not first.isdigit() or (sep and not last.isdigit()):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected A-B, two integers with 0 <= A <= B (e.g. 100-107)"
        )
    low, high = int(first), int(last) if sep else int(first)
    try:
        check_seed_ranges(text, [(low, high)])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return list(range(low, high + 1))


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "validate",
        parents=[
            options.storage("the study's Optuna storage (default ROOT/optuna.db)"),
            options.tracking_uri("the study's MLflow store (default ROOT/mlflow.db)"),
            options.ray_address(),
            options.root(),
        ],
        help="train a study's best trials again on held-out seeds, and tabulate them",
    )
    p.add_argument("study", help="study name (its Optuna study and MLflow experiment)")
    p.add_argument(
        "--top-k",
        type=positive_int,
        required=True,
        metavar="K",
        help="validate the K best complete trials (by the study loss; 1 .. complete trials)",
    )
    p.add_argument(
        "--seeds",
        type=seed_range,
        required=True,
        metavar="A-B",
        help="held-out seeds A to B (none of the study's tuning seeds)",
    )
    p.add_argument(
        "--episodes",
        type=int_at_least(2),
        default=None,
        help="training episodes per seed (>= 2; default: the study's own)",
    )
    p.add_argument(
        "--test-episodes",
        type=nonnegative_int,
        default=None,
        help="greedy test episodes per seed (>= 0; default: the study's own)",
    )
    p.add_argument(
        "--spec",
        type=Path,
        default=None,
        help="the study's spec, for its [parallel] settings and demonstration file "
        "(default: the settings the study stored; checked against them)",
    )
    p.add_argument(
        "--out", type=markdown_file, default=None, help="also write the table here (a .md file)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from studies.engine import Engine, SweepInterrupted, SweepOptions
    from studies.kinds.validation import ValidationKind, ValidationSummary
    from studies.spec import load_spec
    from studies.validation import plan_validation, seeds_text

    storage = args.storage or default_storage(args.root)
    tracking, _ = options.chosen_tracking(args)
    check_ray_address(args.ray_address)
    spec = None if args.spec is None else load_spec(args.spec)
    plan = plan_validation(
        args.study,
        storage,
        tracking,
        top_k=args.top_k,
        seeds=args.seeds,
        episodes=args.episodes,
        test_episodes=args.test_episodes,
        spec=spec,
        spec_source="" if args.spec is None else str(args.spec),
    )
    trials = ", ".join(str(w.number) for w in plan.winners)
    best = "best trial" if plan.top_k == 1 else f"{plan.top_k} best trials"
    numbers = "trial" if plan.top_k == 1 else "trials"
    print(
        f"validating the {best} of study {plan.study!r} ({numbers} {trials}) "
        f"on seeds {seeds_text(plan.seeds)}: {plan.episodes} episodes, "
        f"{plan.test_episodes} test episodes per seed"
    )
    engine = Engine(
        ValidationKind(plan),
        SweepOptions(
            storage=storage, tracking_uri=tracking, ray_address=args.ray_address, root=args.root
        ),
    )
    bars = Bars()
    try:
        summary: ValidationSummary = engine.run(bars)
    except SweepInterrupted as stop:
        bars.close()
        print(
            f"lander {args.command}: interrupted; {stop.interrupted} running validations "
            "marked interrupted; run the same command to resume",
            file=sys.stderr,
        )
        return stop_status()
    finally:
        bars.close()
    if summary.trained == 0:
        print("every validation is recorded already (MLflow); nothing trained")
    print()
    print(summary.markdown, end="")
    print(
        f"\nrecorded in MLflow: experiment {plan.study!r} ({summary.experiment_id}), "
        f"summary run {summary.summary_run} ({VALIDATION_TABLE_FILE})"
    )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(summary.markdown)
        print(f"wrote {args.out}")
    if summary.failed:
        print(
            f"lander {args.command}: {summary.failed} validations failed; run the same "
            "command to train them again",
            file=sys.stderr,
        )
    return 0
