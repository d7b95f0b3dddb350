"""``lander changed-env``: online EQLM in the changed environment (§6.3.4).

Reads the pretraining runs of an eqlm-grid from its MLflow store, writes the results
(``changed_env.csv``, ``figure_6_7.png``, ``table_6_7.md``) into ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cli import options
from cli.args import nonnegative_int, output_dir, positive_int
from studies.spec import SpecError


def add_parser(sub: Any) -> None:
    c = sub.add_parser(
        "changed-env",
        parents=[options.tracking_uri(), options.root()],
        help="online EQLM in the changed environment (§6.3.4)",
    )
    c.add_argument("spec", type=Path, help="the eqlm-grid spec whose runs to use")
    c.add_argument("--pretrain", type=nonnegative_int, required=True, help="pretraining run")
    c.add_argument("--init", type=nonnegative_int, required=True, help="initialisation")
    c.add_argument(
        "--max-exponent", type=positive_int, default=8, help="N_ep = 2^1 .. 2^max (>= 1)"
    )
    c.add_argument(
        "--seeds",
        type=positive_int,
        default=10,
        help="how many update seeds, 0 .. N-1 (>= 1; a count, not a list as in train)",
    )
    c.add_argument("--test-episodes", type=positive_int, default=500, help="test episodes (>= 1)")
    c.add_argument(
        "--terminal-descent",
        action="store_true",
        help="hand over to the optimiser at 10 m for the last part of the descent",
    )
    c.add_argument("--out", type=output_dir, required=True, help="folder for the results")
    c.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from studies.changed_env import changed_env_study, plot_figure_6_7, table_6_7
    from studies.eqlm_grid import GridSpec
    from studies.spec_files import read_spec

    grid = read_spec(args.spec)
    if not isinstance(grid, GridSpec):
        raise SpecError(
            f"{args.spec}: kind = {grid.kind!r}; changed-env needs an eqlm-grid spec "
            "(kind = 'eqlm-grid')"
        )
    if args.pretrain >= grid.pretrain.runs:
        raise ValueError(
            f"--pretrain {args.pretrain}: grid {grid.name!r} has pretraining runs "
            f"0..{grid.pretrain.runs - 1}"
        )
    if args.init >= grid.inits:
        raise ValueError(
            f"--init {args.init}: grid {grid.name!r} has initialisations 0..{grid.inits - 1}"
        )
    uri, what = options.chosen_tracking(args, grid.tracking_uri, args.spec)
    options.open_existing_tracking(uri, what)
    frame = changed_env_study(
        grid,
        uri,
        args.pretrain,
        args.init,
        range(1, args.max_exponent + 1),
        args.seeds,
        args.test_episodes,
        args.terminal_descent,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(args.out / "changed_env.csv", index=False)
    plot_figure_6_7(frame, args.out / "figure_6_7.png")
    table = table_6_7(frame)
    (args.out / "table_6_7.md").write_text(table.to_markdown(index=False, floatfmt=".3f"))
    print(table.to_markdown(index=False, floatfmt=".3f"))
    print(f"wrote {args.out}/changed_env.csv, figure_6_7.png and table_6_7.md")
    return 0
