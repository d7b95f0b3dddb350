"""``lander report`` and ``lander dashboard``."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import Any


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("report", help="a static HTML report of an experiment (offline)")
    p.add_argument("--experiment", required=True)
    p.add_argument("--tracking-uri", default=None)
    p.add_argument("--root", type=Path, default=Path("runs"))
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--ui-url", default="http://127.0.0.1:5000", help="MLflow UI for the links")
    p.set_defaults(func=cmd_report)
    d = sub.add_parser("dashboard", help="optuna-dashboard on a study's storage (127.0.0.1)")
    d.add_argument("study", help="study name (printed in the URL hint)")
    d.add_argument("--storage", default=None)
    d.add_argument("--root", type=Path, default=Path("runs"))
    d.add_argument("--port", type=int, default=8080)
    d.set_defaults(func=cmd_dashboard)


def cmd_report(args: argparse.Namespace) -> int:
    from dashboards.report import build_report
    from studies.engine import default_tracking_uri

    uri = args.tracking_uri or default_tracking_uri(args.root)
    index = build_report(args.experiment, uri, args.out, ui_url=args.ui_url)
    print(f"wrote {index} (open it in a browser; it needs no network)")
    return 0


def cmd_dashboard(args: argparse.Namespace) -> int:
    from studies.engine import default_storage

    storage = args.storage or default_storage(args.root)
    print(
        f"optuna-dashboard for study {args.study!r} on http://127.0.0.1:{args.port} "
        f"(storage {storage}); Ctrl-C stops it"
    )
    # optuna-dashboard's console entry point, run by this interpreter (no __main__).
    code = (
        "import sys; from optuna_dashboard._cli import main; "
        "sys.argv[0] = 'optuna-dashboard'; main()"
    )
    cmd = [
        sys.executable,
        "-c",
        code,
        storage,
        "--host",
        "127.0.0.1",
        "--port",
        str(args.port),
        "--quiet",
    ]
    sys.stdout.flush()
    return subprocess.call(cmd)
