"""``lander export``: write a study's trials table (md, csv or html) and parallel plot.

Read-only: the storage is opened with ``create=False`` and never changed.
"""

from __future__ import annotations

import argparse
import html
from typing import Any

from cli import options
from cli.args import output_file
from studies.errors import StudyError
from studies.stores import default_storage

_SUFFIXES = {".md": "md", ".csv": "csv", ".html": "html", ".htm": "html"}
"""The table format an ``--out`` suffix stands for when ``--format`` is not given."""
PRUNED_NOTE = (
    "PRUNED rows: loss is the last value the pruner was told (the score of a partial curve, "
    "or one seed's loss for wilcoxon), not a finished trial's score."
)
"""Below a table (markdown, HTML) that lists pruned trials (``--all``)."""


def add_parser(sub: Any) -> None:
    e = sub.add_parser(
        "export",
        parents=[
            options.storage("Optuna storage URL (default ROOT/optuna.db)"),
            options.root(),
        ],
        help="write a study's trials table (and parallel plot)",
    )
    e.add_argument("study", help="study name")
    e.add_argument(
        "--format",
        choices=["csv", "md", "html"],
        default=None,
        help="table format (default: from --out's suffix .md, .csv or .html; md on stdout)",
    )
    e.add_argument("--out", type=output_file, default=None, help="file (default: stdout)")
    e.add_argument(
        "--all",
        action="store_true",
        help="also list failed, interrupted, pruned and running trials (default: complete only)",
    )
    e.add_argument(
        "--plot",
        type=output_file,
        default=None,
        metavar="STEM",
        help="also write the parallel-coordinate plot as STEM.png and STEM.html",
    )
    e.set_defaults(func=run)


def _html_page(frame: Any, title: str, note: str = "") -> str:
    table = frame.to_html(index=False, na_rep="", border=0, classes="trials")
    if note:
        table += f"\n<p>{html.escape(note)}</p>"
    style = (
        "body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
        "th,td{padding:.25em .6em;border-bottom:1px solid #ccc;text-align:right}"
        "th{background:#f0f0f0}"
    )
    return (
        f'<!doctype html>\n<html><head><meta charset="utf-8"><title>{html.escape(title)}'
        f"</title><style>{style}</style></head>\n<body><h1>{html.escape(title)}</h1>\n"
        f"{table}\n</body></html>\n"
    )


def run(args: argparse.Namespace) -> int:
    from studies.trials import trials_frame

    fmt = args.format
    if fmt is None and args.out is None:
        fmt = "md"
    elif fmt is None:
        suffix = args.out.suffix.lower()
        if suffix not in _SUFFIXES:
            raise ValueError(
                f"--out {args.out}: suffix {suffix or '(none)'!r} is not one of "
                f"{', '.join(_SUFFIXES)}; use one, or pass --format csv|md|html"
            )
        fmt = _SUFFIXES[suffix]
    storage = args.storage or default_storage(args.root)
    try:
        study, frame = trials_frame(args.study, storage, include_all=args.all)
    except StudyError as exc:
        if "no such" not in str(exc):
            raise
        raise StudyError(f"{'--storage' if args.storage else '--root'}: {exc}") from None
    complete = sum(t.state.name == "COMPLETE" for t in study.get_trials(deepcopy=False))
    if args.plot is not None and complete == 0:
        raise StudyError(f"--plot: study {args.study!r} has no complete trials to plot yet")
    which = "trials" if args.all else "complete trials"
    title = f"Study {args.study}: {len(frame)} {which}"
    pruned = bool(len(frame)) and bool((frame["state"] == "PRUNED").any())
    if fmt == "csv":
        text = frame.to_csv(index=False)
    elif fmt == "html":
        text = _html_page(frame, title, PRUNED_NOTE if pruned else "")
    else:
        text = frame.to_markdown(index=False) if len(frame) else f"({title})"
        if pruned:
            text += f"\n\n{PRUNED_NOTE}"
    if args.out is None:
        print(text)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text if text.endswith("\n") else text + "\n")
        print(f"wrote {args.out} ({fmt}, {len(frame)} {which})")
    if args.plot is not None:
        from studies.plots import write_parallel_coordinates

        png, page = write_parallel_coordinates(study, args.plot)
        print(f"wrote {png} and {page} (parallel coordinates of {complete} complete trials)")
    return 0
