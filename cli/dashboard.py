"""``lander dashboard``: optuna-dashboard on a study's storage, on 127.0.0.1.

The storage is opened read-only (``create=False``); the server runs as a child process
(:func:`cli.serve.run_server`) that stops with ``lander``.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from cli import options
from cli.args import port
from cli.serve import check_port_free, run_server
from studies.stores import default_storage, mask_url, open_storage
from studies.trials import load_trial_study

_STORAGE_ENV = "LANDER_DASHBOARD_STORAGE"
"""How the dashboard child gets its storage URL (not argv, where `ps` would show it)."""


def add_parser(sub: Any) -> None:
    d = sub.add_parser(
        "dashboard",
        parents=[options.storage("Optuna storage (default ROOT/optuna.db)"), options.root()],
        help="optuna-dashboard on a study's storage (127.0.0.1)",
    )
    d.add_argument("study", help="the study to show (must be in the storage)")
    d.add_argument("--port", type=port, default=8080)
    d.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    url = args.storage or default_storage(args.root)
    load_trial_study(args.study, url, "show")  # refuses a missing storage or study, in one line
    check_port_free(args.port)
    print(
        f"optuna-dashboard for study {args.study!r} on http://127.0.0.1:{args.port} "
        f"(storage {mask_url(url)}); Ctrl-C stops it"
    )
    code = "from cli.dashboard import dashboard_child; dashboard_child()"
    os.environ[_STORAGE_ENV] = url
    try:
        return run_server(
            [sys.executable, "-c", code, "127.0.0.1", str(args.port)],
            ready_url=f"http://127.0.0.1:{args.port}/",
        )
    finally:
        os.environ.pop(_STORAGE_ENV, None)


def dashboard_child() -> None:
    """The server process: optuna-dashboard's public ``run_server`` on a read-only storage."""
    import optuna_dashboard

    host, number = sys.argv[1], int(sys.argv[2])
    storage = open_storage(os.environ[_STORAGE_ENV], create=False)
    optuna_dashboard.run_server(storage, host=host, port=number)
