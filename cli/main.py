"""The ``lander`` command line: the parser of every subcommand, and the error contract.

Bad input exits 2 with one line on stderr naming the option or field; an interrupt exits
128 + its signal (Ctrl-C 130, SIGTERM 143, SIGHUP 129); anything else is a bug, reported
on one line with exit status 1.
"""

from __future__ import annotations

import argparse
import logging
import os
import shlex
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from cli import (
    changed_env,
    dashboard,
    demos,
    export,
    numerics,
    pareto,
    progress,
    report,
    reproduce,
    rollout,
    sweep,
    train,
    ui,
    validate,
)
from lander import numerics as arithmetic
from studies import run_context
from studies.engine.signals import stop_status
from studies.errors import StudyError
from studies.stores import quiet_artifact_downloads

COMMANDS = (
    rollout,
    train,
    demos,
    report,
    dashboard,
    sweep,
    export,
    changed_env,
    ui,
    pareto,
    reproduce,
    validate,
    numerics,
)
"""The subcommand modules, in the order ``lander --help`` lists them; each has
``add_parser(sub)`` (``sweep`` adds ``sweep`` and ``quickstart``)."""


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line: the message and where help is.

    argparse prints its whole usage block above the message; for ``lander train`` that is
    eight lines a user has to read past. Subcommand parsers are of the same class.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.commands: dict[str, argparse.ArgumentParser] = {}
        """The subcommands' parsers by name (set on ``lander``'s parser)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_command(self, argv: Sequence[str] | None) -> argparse.Namespace:
        """As ``parse_args``, but an unknown option is reported by its subcommand's parser
        (``lander report: error: unrecognized arguments: --all``), not by ``lander``'s."""
        parsed, extra = self.parse_known_args(argv)
        if extra:
            command = self.commands.get(getattr(parsed, "command", ""), self)
            command.error(f"unrecognized arguments: {' '.join(extra)}")
        return parsed


def _version() -> str:
    """The installed distribution's version (``unknown`` when run from a bare tree)."""
    from importlib import metadata

    try:
        return metadata.version("lander-studies")
    except metadata.PackageNotFoundError:
        return "unknown"


def build_parser() -> OneLineParser:
    parser = OneLineParser(
        prog="lander", description="Sweeps and studies of RL agents for Mars powered descent."
    )
    parser.add_argument("--version", action="version", version=f"lander {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    add = sub.add_parser

    def add_with_description(name: str, **kwargs: Any) -> Any:
        # `lander X --help` opens with what X does (its line in `lander --help`), unless
        # the command says more itself
        kwargs.setdefault("description", kwargs.get("help"))
        return add(name, **kwargs)

    sub.add_parser = add_with_description  # type: ignore[method-assign]
    for command in COMMANDS:
        command.add_parser(sub)
    parser.commands = dict(sub.choices)
    return parser


USER_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,
    FileNotFoundError,
    FileExistsError,
    PermissionError,
    IsADirectoryError,
    NotADirectoryError,
    KeyError,
    StudyError,
)
"""Errors caused by what the user asked for: one line, exit status 2."""


def _one_line(exc: BaseException) -> str:
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    lines = [line.strip() for line in text.strip().splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    return lines[0] if len(lines) == 1 else f"{lines[0]} (and {len(lines) - 1} more)"


QUIET_LOGGERS = ("mlflow", "alembic", "ray")
"""Libraries whose INFO lines (database set-up, a local Ray started) would break into the
progress bars; their warnings and errors still show."""


def _quiet_library_logs() -> None:
    quiet_artifact_downloads()
    # MLflow sets its loggers' level from this variable when it is first imported, which a
    # command does after this point (a setLevel now would be undone), and so do Ray workers.
    os.environ.setdefault("MLFLOW_LOGGING_LEVEL", "WARNING")
    for name in QUIET_LOGGERS:  # libraries imported already keep their levels otherwise
        logger = logging.getLogger(name)
        if logger.getEffectiveLevel() < logging.WARNING:
            logger.setLevel(logging.WARNING)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``lander`` command; returns its exit status.

    Bad input exits 2 with one line on stderr naming the option or field; an
    interrupt exits 128 + its signal (130, 143, 129); anything else is a bug, reported
    on one line with exit status 1 (``LANDER_TRACEBACK=1`` shows the traceback).
    """
    parser = build_parser()
    args = parser.parse_command(argv)
    _quiet_library_logs()
    words = list(sys.argv[1:] if argv is None else argv)
    run_context.record_source(shlex.join(["lander", *words]))  # the runs' context tags
    try:
        arithmetic.check()
        progress.plain_every_s()  # a bad LANDER_PROGRESS_EVERY_S: refused before any work
        return int(args.func(args))
    except USER_ERRORS as exc:
        print(f"lander {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lander {args.command}: interrupted", file=sys.stderr)
        return stop_status()
    except BrokenPipeError:
        # The reader went away (`lander ... | head`): not an error of ours. Point stdout at
        # devnull so that the interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as exc:
        if os.environ.get("LANDER_TRACEBACK"):
            raise
        print(
            f"lander {args.command}: internal error: {type(exc).__name__}: {_one_line(exc)} "
            "(LANDER_TRACEBACK=1 shows the traceback; please report it)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
