"""``lander ui``: the MLflow UI on the project's tracking store, on 127.0.0.1."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from cli import options
from cli.args import port, positive_int
from cli.serve import check_port_free, run_server
from studies.stores import mask_url

UI_LANDING = "#/experiments?workflowType=machine_learning"
"""Where ``lander ui`` sends the browser: MLflow 3's experiments list in its classic
(machine-learning) view; without ``workflowType`` it opens the GenAI view, which shows
no runs."""


def add_parser(sub: Any) -> None:
    u = sub.add_parser(
        "ui",
        parents=[options.tracking_uri(), options.root()],
        help="open the MLflow UI on the project's store (127.0.0.1)",
    )
    u.add_argument("--port", type=port, default=5000, help="port on 127.0.0.1 (default 5000)")
    u.add_argument(
        "--workers",
        type=positive_int,
        default=2,
        help="server worker processes (default 2; MLflow's own default is 4)",
    )
    u.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    uri, named = options.chosen_tracking(args)
    options.open_existing_tracking(uri, named)
    check_port_free(args.port)
    url = f"http://127.0.0.1:{args.port}/{UI_LANDING}"
    print(
        f"MLflow UI on {url} (store {mask_url(uri)}); starting, a 'ready' line follows; "
        "Ctrl-C stops it",
        flush=True,
    )
    cmd = [
        sys.executable,
        "-m",
        "mlflow",
        "ui",
        "--backend-store-uri",
        uri,
        "--host",
        "127.0.0.1",
        "--port",
        str(args.port),
        "--workers",
        str(args.workers),
    ]
    return run_server(cmd, ready_url=f"http://127.0.0.1:{args.port}/health", shown_url=url)
