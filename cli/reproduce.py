"""``lander reproduce``: regenerate a result of the thesis beside the thesis's numbers.

With no ID it lists what it regenerates and what each result needs at each scale. With
an ID it runs that result at ``--scale`` (default ``reduced``: the largest budget that
fits in about two hours on a 2-core machine, so that no command starts a multi-day run
unasked; for the fast IDs it equals ``full``), writes ``DIR/table_<ID>.md`` and prints it.
Training goes through the study engine with its stores in ``DIR/stores/<scale>`` (Optuna,
MLflow, checkpoints, shared by the IDs of a scale): the same command after an interrupt
resumes there, and ``lander ui --root DIR/stores/<scale>`` browses the runs.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import textwrap
from pathlib import Path
from typing import Any

from cli import options
from cli.args import output_dir
from cli.sweep import Bars
from studies.engine.signals import stop_status
from studies.reproduce.catalogue import CATALOGUE, SCALES, Entry, Scale, check_request, upstream
from studies.reproduce.result import RunContext
from studies.reproduce.thesis import thesis_data
from studies.stores import check_ray_address

DEFAULT_OUT = Path("runs/reproduce")
WIDTH = 100
"""Columns of the listing."""
INDENT = 15
"""Where the listing's wrapped text continues."""


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "reproduce",
        parents=[options.ray_address()],
        help="regenerate a thesis table beside the thesis's numbers (no ID: list them)",
    )
    p.add_argument(
        "id",
        nargs="?",
        choices=list(CATALOGUE),
        metavar="ID",
        help=f"what to regenerate, one of {', '.join(CATALOGUE)} (omit it to list them)",
    )
    p.add_argument(
        "--scale",
        choices=SCALES,
        help="full: the thesis's budget; reduced: at most about 2 hours on 2 cores "
        "(default); smoke: a few episodes, to try the pipeline (20-35 s)",
    )
    p.add_argument(
        "--out",
        type=output_dir,
        metavar="DIR",
        help=f"folder for table_<ID>.md (figure_<ID>.md for a figure) and the stores of "
        f"its runs, stores/<scale> (default: {DEFAULT_OUT})",
    )
    p.add_argument(
        "--summary",
        type=Path,
        metavar="FILE",
        help="write the summary table at the top of FILE (e.g. REPRODUCTION.md) from the "
        "sections FILE holds: per ID its scale, a verdict from its numbers, and the class of "
        "its cause (studies/reproduce/causes.toml); runs nothing",
    )
    p.set_defaults(func=run)


def _duration(minutes: float) -> str:
    if minutes < 1:
        return "< 1 min"
    return f"~{minutes:.0f} min" if minutes < 120 else f"~{minutes / 60:.0f} h"


def _protocol(entry: Entry) -> str:
    """The thesis's test episodes for the result, in words."""
    data = thesis_data()
    if any(f.id == entry.id for f in data.figures):
        return "a figure without numbers, compared in words"
    if any(h.id == entry.id for h in data.hyperparameters):
        return "the hyperparameters a search chose (no test table of its own)"
    episodes = data.table(entry.id).test_episodes
    if episodes is None:
        return "no test episodes"
    if isinstance(episodes, dict):
        return "test episodes: " + "; ".join(f"{c} {n}" for c, n in episodes.items())
    return f"{episodes} test episodes per agent"


def _wrap(label: str, text: str) -> list[str]:
    """``text`` under a left-hand ``label``, wrapped at WIDTH columns."""
    return textwrap.wrap(
        text, WIDTH, initial_indent=f"      {label:<9}", subsequent_indent=" " * INDENT
    )


def describe(entry: Entry) -> list[str]:
    """The listing's lines for one ID."""
    lines = [f"{entry.id:<5} {entry.title}"]
    rules = {rule.text for rule in entry.selection.values()}
    shows = (
        rules.pop()
        if len(rules) == 1
        else "; ".join(f"{column}: {rule.text}" for column, rule in entry.selection.items())
    )
    lines += _wrap("thesis", f"{_protocol(entry)}; shows {shows}")
    for scale in SCALES:
        when = "< 1 min" if scale == "smoke" else _duration(entry.minutes(scale))
        for i, work in enumerate(entry.work[scale]):
            lead = f"{scale:<9}{when:<10}" if i == 0 else " " * 19
            lines += textwrap.wrap(
                work.describe(), WIDTH, initial_indent=f"      {lead}", subsequent_indent=" " * 25
            )
    if entry.after:
        before = upstream(entry.id)
        extra = {s: sum(CATALOGUE[b].minutes(s) for b in before) for s in ("reduced", "full")}
        lines += _wrap(
            "after",
            f"{', '.join(before)}, which {'runs' if len(before) == 1 else 'run'} first unless "
            f"the stores hold {'it' if len(before) == 1 else 'them'} (adding "
            f"{_duration(extra['reduced'])} at reduced, {_duration(extra['full'])} at full)",
        )
    for note in entry.notes:
        lines += _wrap("note", note)
    return lines


def listing() -> str:
    """Every ID with what it needs at each scale."""
    head = textwrap.wrap(
        "lander reproduce ID [--scale full|reduced|smoke] [--out DIR] [--ray-address A] "
        "regenerates one of "
        "these beside the thesis's numbers. Scales: full = the thesis's budget; reduced = "
        "the most that fits in about 2 hours on 2 cores (the default; more seeds than full "
        "where full is short); smoke = a few episodes, to try the pipeline: under 20 s on a "
        "running Ray of an idle machine, 20-35 s from a new shell, which starts one. A "
        "scale that cuts the thesis's training episodes cuts epsilon's decay N_eps alike "
        "(and a search's N_eps range), so the schedule keeps its shape. The "
        "times below are estimates for a 2-core Intel Xeon. On an AMD EPYC, batching seeds "
        "gains less (BENCHMARKS.md): Tables 5.4 and A.3, 8 seeds per process, took 2.3 and 2 "
        "times their estimates there, partly beside other work.",
        WIDTH,
    )
    body = [line for e in CATALOGUE.values() for line in describe(e)]
    return "\n".join([*head, "", *body])


def summarise(args: argparse.Namespace) -> int:
    """``--summary FILE``: the summary table written into FILE, and printed."""
    from studies.reproduce.summary import write_summary

    given = [f"--{n}" for n in ("scale", "out") if getattr(args, n) is not None]
    if args.id is not None or given:
        extra = " and ".join([*([args.id] if args.id else []), *given])
        raise ValueError(
            f"--summary with {extra}; allowed: lander reproduce --summary FILE alone (it "
            "reads FILE's sections and runs nothing)"
        )
    print(write_summary(args.summary), end="")
    print(f"written to {args.summary}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.summary is not None:
        return summarise(args)
    if args.id is None:
        given = [f"--{n}" for n in ("scale", "out") if getattr(args, n) is not None]
        given += ["--ray-address"] if getattr(args, "ray_address_typed", False) else []
        if given:  # (RAY_ADDRESS in the environment alone is not refused)
            raise ValueError(
                f"{' and '.join(given)} without an ID; allowed: lander reproduce ID "
                f"[options], one of {', '.join(CATALOGUE)} (no ID and no option: the listing)"
            )
        print(listing())
        return 0
    scale: Scale = args.scale or "reduced"
    args.out = args.out or DEFAULT_OUT
    check_request(args.id, scale)  # before any work, any file or the runners' imports
    check_ray_address(args.ray_address)
    from studies.engine.signals import raise_if_stopped, stop_acted_on, stop_signals_raise
    from studies.reproduce.run import output_name, reproduce, stores_folder

    command = shlex.join(["lander", "reproduce", args.id, "--scale", scale, "--out", str(args.out)])
    after = upstream(args.id)
    if after:
        print(
            f"lander reproduce: {args.id} builds on {', '.join(after)}: they run first, or are "
            f"read back from {args.out / 'stores' / scale} if they ran",
            file=sys.stderr,
        )
    bars = Bars()
    context = RunContext(scale, stores_folder(args.out.absolute(), scale), args.ray_address, bars)
    try:
        with stop_signals_raise():  # a stop swallowed outside the engine is not lost either
            text, _ = reproduce(args.id, context, command)
            raise_if_stopped()
    except KeyboardInterrupt:
        stop_acted_on()
        bars.close()
        print(
            f"lander reproduce: interrupted; what finished is kept in {context.stores}; "
            "run the same command to resume",
            file=sys.stderr,
        )
        return stop_status()
    finally:
        bars.close()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / output_name(args.id)
    path.write_text(text)
    print(text)
    print(f"written to {path}")
    return 0
