"""``lander report``: a static HTML report of an experiment (offline, read-only).

The stores are opened with ``create=False``: pointed at a missing database the command
fails with one line and creates nothing.
"""

from __future__ import annotations

import argparse
from typing import Any

from cli import options
from cli.args import http_url, output_dir

STORAGE_HELP = (
    "the study's Optuna storage (default: the runs' lander.optuna_storage tag; "
    "its password, which tags never hold, comes from this URL or LANDER_STORAGE_PASSWORD)"
)


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "report",
        parents=[
            options.tracking_uri("MLflow store (default ROOT/mlflow.db)"),
            options.root(),
            options.storage(STORAGE_HELP),
        ],
        help="a static HTML report of an experiment (offline)",
    )
    p.add_argument("--experiment", required=True, help="MLflow experiment (= study name)")
    p.add_argument("--out", type=output_dir, required=True, help="folder for index.html")
    p.add_argument(
        "--ui-url",
        type=http_url,
        default="http://127.0.0.1:5000",
        help="MLflow UI for the links (an http(s) URL)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dashboards.report import build_report

    uri, _ = options.chosen_tracking(args)
    index = build_report(args.experiment, uri, args.out, ui_url=args.ui_url, storage=args.storage)
    print(f"wrote {index} (open it in a browser; it needs no network)")
    return 0
