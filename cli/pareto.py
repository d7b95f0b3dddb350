"""``lander pareto``: the non-dominated runs of an experiment as a Table 6.2.

Which runs count, the default objectives and the table are those of :mod:`studies.pareto`,
the same as in the HTML report.
"""

from __future__ import annotations

import argparse
from typing import Any

from cli import options
from cli.args import output_file
from studies.stores import experiment_id, open_tracking

SHORT_DEFAULT = "mean_xy_pos,max_xy_pos,mean_xy_vel,max_xy_vel,mean_z_vel,max_z_vel"


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "pareto",
        parents=[options.tracking_uri("MLflow store (default ROOT/mlflow.db)"), options.root()],
        help="non-dominated runs of an experiment as a Table 6.2",
    )
    p.add_argument("--experiment", required=True, help="MLflow experiment (= study name)")
    p.add_argument(
        "--objectives",
        default=SHORT_DEFAULT,
        metavar="LIST",
        help="comma-separated objectives to minimise, each STAT_NAME with STAT one of "
        "mean, max, min, std and NAME one of xy_pos, xy_vel, z_vel, fuel (e.g. max_fuel; "
        "a bare NAME means mean_NAME); default: mean and max of xy_pos, xy_vel, z_vel",
    )
    p.add_argument(
        "--maximize", default="", metavar="LIST", help="objectives to maximise instead (same names)"
    )
    p.add_argument("--filter", default=None, help="an MLflow filter on the seed/cell runs")
    p.add_argument("--format", choices=["md", "csv", "tex", "html"], default="md")
    p.add_argument("--out", type=output_file, default=None, help="write the table to FILE")
    p.add_argument(
        "--plot", type=output_file, default=None, help="pairwise scatter PNG of the front"
    )
    p.set_defaults(func=run)


def _bare_as_mean(text: str) -> str:
    """``xy_pos,max_fuel`` -> ``mean_xy_pos,max_fuel``: a bare short name is its mean."""
    from studies.pareto import ALIASES

    names = [n.strip() for n in text.split(",")]
    return ",".join(f"mean_{n}" if n in ALIASES else n for n in names)


def _short(column: str) -> str:
    """The name a user types for a metric column: ``max_fuel_kg`` -> ``max_fuel``."""
    from studies.pareto import ALIASES

    stat, _, rest = column.partition("_")
    for short, full in ALIASES.items():
        if rest == full:
            return f"{stat}_{short}"
    return column


def run(args: argparse.Namespace) -> int:
    from studies.pareto import (
        CONFIG_COLUMNS,
        TABLE_TITLE,
        counted_runs,
        front_table,
        pareto_front,
        parse_objectives,
        plot_front,
        runs_frame,
        write_table,
    )

    objectives = parse_objectives(_bare_as_mean(args.objectives))
    maximize = parse_objectives(_bare_as_mean(args.maximize))
    if not objectives and not maximize:
        raise ValueError("--objectives: give at least one objective, e.g. mean_xy_pos")
    uri, _ = options.chosen_tracking(args)
    client = open_tracking(uri, create=False)
    eid = experiment_id(client, args.experiment, uri)
    runs = counted_runs(client, eid, args.filter)
    if not runs:
        raise ValueError(
            f"--experiment {args.experiment!r}: no seed runs of complete trials or finished "
            f"cells match {args.filter or '(no filter)'!r}"
        )
    frame = runs_frame(runs)
    wanted = objectives + [m for m in maximize if m not in objectives]
    missing = [o for o in wanted if o not in frame.columns]
    if missing:
        available = sorted(c for c in frame.columns if c != "run_id" and c not in CONFIG_COLUMNS)
        option = "--objectives" if missing[0] in objectives else "--maximize"
        shown = [_short(m) for m in missing]
        allowed = sorted(dict.fromkeys(_short(c) for c in available))
        raise ValueError(f"{option}: {shown} are not recorded; allowed: {allowed}")
    front = pareto_front(frame, wanted, maximize)
    table = front_table(front, wanted, maximize)
    text = write_table(table, args.format, args.out)
    if args.out is None:
        if args.format == "md":
            print(f"{TABLE_TITLE}\n")
        print(text)
    else:
        print(f"wrote {args.out} ({args.format}, {len(table)} rows)")
    dropped = front.attrs.get("dropped_nan", 0)
    print(
        f"{len(front)} of {len(frame)} runs on the front over {', '.join(wanted)}"
        + (f"; {dropped} left out for missing (NaN) metrics" if dropped else "")
    )
    if args.plot is not None:
        plot_front(frame, front, wanted, args.plot)
        print(f"wrote {args.plot}")
    return 0
