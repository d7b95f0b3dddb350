"""Progress bars for a terminal, and plain lines every so often for a log file.

On a terminal a bar redraws itself in place. Off one (stderr redirected to a file, a
scheduler's log, a pipe) each redraw would be a line of its own, dozens a minute: there
the bar is printed as a plain line at most every :data:`PLAIN_EVERY_S` seconds (or
``$LANDER_PROGRESS_EVERY_S``), and once when it ends.
"""

from __future__ import annotations

import os
import sys
from typing import Any, TextIO

from tqdm import tqdm

PLAIN_EVERY_S = 30.0
"""Seconds between the plain lines of a bar off a terminal, unless :data:`EVERY_VAR` says."""
EVERY_VAR = "LANDER_PROGRESS_EVERY_S"


class ProgressSettingError(ValueError):
    """:data:`EVERY_VAR` holds no number of seconds >= 0."""


def plain_every_s() -> float:
    """Seconds between plain lines: ``$LANDER_PROGRESS_EVERY_S``, else :data:`PLAIN_EVERY_S`."""
    shown = os.environ.get(EVERY_VAR)
    if shown is None or not shown.strip():
        return PLAIN_EVERY_S
    try:
        seconds = float(shown)
    except ValueError:
        seconds = -1.0
    if not seconds >= 0:  # also NaN
        raise ProgressSettingError(f"{EVERY_VAR}={shown!r}; allowed: a number of seconds >= 0")
    return seconds


class _Lines:
    """A stream that turns tqdm's in-place redraws (``\\r`` + text) into whole lines."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream

    def write(self, text: str) -> int:
        line = text.replace("\r", "").rstrip()
        if line:
            self.stream.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


def _on_terminal(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def progress_bar(**kwargs: Any) -> tqdm[Any]:
    """A tqdm bar on stderr: redrawn in place on a terminal; elsewhere a plain line every
    :func:`plain_every_s` seconds and at the end."""
    stream = sys.stderr
    if _on_terminal(stream):
        return tqdm(file=stream, dynamic_ncols=True, **kwargs)
    every = plain_every_s()
    return tqdm(
        file=_Lines(stream),
        mininterval=every,
        maxinterval=every,
        ncols=100,
        ascii=True,
        **kwargs,
    )


__all__ = ["EVERY_VAR", "PLAIN_EVERY_S", "ProgressSettingError", "plain_every_s", "progress_bar"]
