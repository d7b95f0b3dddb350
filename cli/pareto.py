"""``lander pareto``: the non-dominated runs of an experiment as a Table 6.2.

Which runs count, the default objectives and the table are those of :mod:`studies.pareto`,
the same as in the HTML report.
"""

from __future__ import annotations

import argparse
from typing import Any

from cli import options
from cli.args import output_file
from studies.stores import default_tracking_uri, experiment_id, open_tracking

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
        help=f"comma-separated, minimised (default {SHORT_DEFAULT}); "
        "short names xy_pos, xy_vel, z_vel, fuel",
    )
    p.add_argument("--maximize", default="", help="objectives to maximise instead")
    p.add_argument("--filter", default=None, help="an MLflow filter on the seed/cell runs")
    p.add_argument("--format", choices=["md", "csv", "tex", "html"], default="md")
    p.add_argument("--out", type=output_file, default=None, help="write the table to FILE")
    p.add_argument(
        "--plot", type=output_file, default=None, help="pairwise scatter PNG of the front"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from studies.pareto import (
        TABLE_TITLE,
        counted_runs,
        front_table,
        pareto_front,
        parse_objectives,
        plot_front,
        runs_frame,
        write_table,
    )

    objectives = parse_objectives(args.objectives)
    maximize = parse_objectives(args.maximize)
    if not objectives and not maximize:
        raise ValueError("--objectives: give at least one objective, e.g. mean_xy_pos")
    uri = args.tracking_uri or default_tracking_uri(args.root)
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
        available = sorted(
            c for c in frame.columns if c not in ("run_id", "trial", "seed", "pretrain", "init")
        )
        option = "--objectives" if missing[0] in objectives else "--maximize"
        raise ValueError(f"{option}: {missing} are not recorded; allowed: {available}")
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
