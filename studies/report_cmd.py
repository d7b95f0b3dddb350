"""``lander report`` and ``lander dashboard``: read-only views of stored results.

Both open their stores with ``create=False``: pointed at a missing database they fail with
one line and create nothing.
"""

from __future__ import annotations

import argparse
import errno
import os
import socket
import sys
from pathlib import Path
from typing import Any

from studies.cli_args import output_dir, port
from studies.errors import StudyError
from studies.stores import default_storage, default_tracking_uri, mask_url, open_storage

_STORAGE_ENV = "LANDER_DASHBOARD_STORAGE"
"""How the dashboard child gets its storage URL (not argv, where `ps` would show it)."""


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("report", help="a static HTML report of an experiment (offline)")
    p.add_argument("--experiment", required=True, help="MLflow experiment (= study name)")
    p.add_argument("--tracking-uri", default=None, help="MLflow store (default ROOT/mlflow.db)")
    p.add_argument("--root", type=Path, default=Path("runs"))
    p.add_argument(
        "--storage",
        default=None,
        help="the study's Optuna storage (default: the runs' lander.optuna_storage tag; "
        "its password, which tags never hold, comes from this URL or LANDER_STORAGE_PASSWORD)",
    )
    p.add_argument("--out", type=output_dir, required=True, help="folder for index.html")
    p.add_argument("--ui-url", default="http://127.0.0.1:5000", help="MLflow UI for the links")
    p.set_defaults(func=cmd_report)
    d = sub.add_parser("dashboard", help="optuna-dashboard on a study's storage (127.0.0.1)")
    d.add_argument("study", help="the study to show (must be in the storage)")
    d.add_argument("--storage", default=None, help="Optuna storage (default ROOT/optuna.db)")
    d.add_argument("--root", type=Path, default=Path("runs"))
    d.add_argument("--port", type=port, default=8080)
    d.set_defaults(func=cmd_dashboard)


def cmd_report(args: argparse.Namespace) -> int:
    from dashboards.report import build_report

    uri = args.tracking_uri or default_tracking_uri(args.root)
    index = build_report(args.experiment, uri, args.out, ui_url=args.ui_url, storage=args.storage)
    print(f"wrote {index} (open it in a browser; it needs no network)")
    return 0


def study_names(storage: Any) -> list[str]:
    import optuna

    return sorted(s.study_name for s in optuna.get_all_study_summaries(storage))


def check_port_free(number: int) -> None:
    """Fail in one line when 127.0.0.1:PORT is taken (before starting any server)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", number))
        except OSError as exc:
            why = "in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
            raise StudyError(
                f"--port {number}: 127.0.0.1:{number} is {why}; pick another"
            ) from None


def cmd_dashboard(args: argparse.Namespace) -> int:
    from studies.serve import run_server

    url = args.storage or default_storage(args.root)
    names = study_names(open_storage(url, create=False))
    if args.study not in names:
        raise ValueError(
            f"study {args.study!r} is not in {mask_url(url)}; studies there: {names or 'none'}"
        )
    check_port_free(args.port)
    print(
        f"optuna-dashboard for study {args.study!r} on http://127.0.0.1:{args.port} "
        f"(storage {mask_url(url)}); Ctrl-C stops it"
    )
    code = "from studies.report_cmd import dashboard_child; dashboard_child()"
    os.environ[_STORAGE_ENV] = url
    try:
        return run_server([sys.executable, "-c", code, "127.0.0.1", str(args.port)])
    finally:
        os.environ.pop(_STORAGE_ENV, None)


def dashboard_child() -> None:
    """The server process: optuna-dashboard's public ``run_server`` on a read-only storage."""
    import optuna_dashboard

    host, number = sys.argv[1], int(sys.argv[2])
    storage = open_storage(os.environ[_STORAGE_ENV], create=False)
    optuna_dashboard.run_server(storage, host=host, port=number)
