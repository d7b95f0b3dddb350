"""``lander pareto``: the non-dominated runs of an experiment as a Table 6.2."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from studies.stores import default_tracking_uri

ALIASES = {
    "xy_pos": "xy_position_m",
    "xy_vel": "xy_velocity_mps",
    "z_vel": "z_velocity_mps",
    "fuel": "fuel_kg",
}
DEFAULT_OBJECTIVES = "mean_xy_pos,max_xy_pos,mean_xy_vel,max_xy_vel,mean_z_vel,max_z_vel"


def _objective_name(name: str) -> str:
    stat, _, rest = name.partition("_")
    return f"{stat}_{ALIASES.get(rest, rest)}" if stat in ("mean", "max", "min", "std") else name


def add_pareto_parser(sub: Any) -> None:
    p = sub.add_parser("pareto", help="non-dominated runs of an experiment as a Table 6.2")
    p.add_argument("--experiment", required=True, help="MLflow experiment (= study name)")
    p.add_argument("--tracking-uri", default=None)
    p.add_argument("--root", type=Path, default=Path("runs"))
    p.add_argument(
        "--objectives",
        default=DEFAULT_OBJECTIVES,
        help="comma-separated, e.g. mean_xy_pos,max_z_vel,mean_fuel (minimised)",
    )
    p.add_argument("--maximize", default="", help="objectives to maximise instead")
    p.add_argument("--filter", default=None, help="an MLflow filter on the runs")
    p.add_argument("--format", choices=["md", "csv", "tex", "html"], default="md")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--plot", type=Path, default=None, help="pairwise scatter PNG of the front")
    p.set_defaults(func=cmd_pareto)


def runs_frame(experiment: str, tracking_uri: str, filter_string: str | None) -> Any:
    """Seed runs of an experiment with their test statistics as plain columns."""
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri)
    if client.get_experiment_by_name(experiment) is None:
        names = sorted(e.name for e in client.search_experiments())
        raise ValueError(f"no experiment {experiment!r} in {tracking_uri}; available: {names}")
    import pandas as pd

    mlflow.set_tracking_uri(tracking_uri)
    found = []
    for kind in ("seed", "cell"):  # seed runs of studies, cell runs of EQLM grids
        base = f"tags.`lander.kind` = '{kind}'"
        query = base if not filter_string else f"{base} and {filter_string}"
        frame = mlflow.search_runs(
            experiment_names=[experiment], filter_string=query, output_format="pandas"
        )
        if not frame.empty:
            found.append(frame)
    if not found:
        raise ValueError(
            f"no seed or cell runs in {experiment!r} match {filter_string or '(no filter)'!r}"
        )
    runs = pd.concat(found, ignore_index=True)
    out = runs[["run_id"]].copy()
    for tag in ("trial", "seed", "pretrain", "init"):
        col = f"tags.lander.{tag}"
        if col in runs:
            out[tag] = runs[col]
    for col in runs.columns:
        if col.startswith("metrics.test_"):
            out[col[len("metrics.test_") :]] = runs[col]
    return out


def cmd_pareto(args: argparse.Namespace) -> int:
    from studies.pareto import pareto_front, plot_front, table_62, write_table

    uri = args.tracking_uri or default_tracking_uri(args.root)
    frame = runs_frame(args.experiment, uri, args.filter)
    objectives = [_objective_name(o.strip()) for o in args.objectives.split(",") if o.strip()]
    maximize = [_objective_name(o.strip()) for o in args.maximize.split(",") if o.strip()]
    missing = [o for o in objectives + maximize if o not in frame.columns]
    if missing:
        available = sorted(c for c in frame.columns if c not in ("run_id", "trial", "seed"))
        raise ValueError(f"objectives {missing} are not recorded; available: {available}")
    front = pareto_front(frame, objectives + [m for m in maximize if m not in objectives], maximize)
    metrics = sorted({o.split("_", 1)[1] for o in objectives + maximize})
    text = write_table(table_62(front, metrics), args.format, args.out)
    if args.out is None:
        print(text)
    dropped = front.attrs.get("dropped_nan", 0)
    print(
        f"{len(front)} of {len(frame)} runs on the front"
        + (f"; {dropped} left out for missing (NaN) metrics" if dropped else "")
    )
    if args.plot is not None:
        plot_front(frame, front, objectives, args.plot)
        print(f"wrote {args.plot}")
    return 0
