"""Progress bars for a terminal, and plain lines every so often for a log file.

On a terminal a bar redraws itself in place. Off one (stderr redirected to a file, a
scheduler's log, a pipe) each redraw would be a line of its own, dozens a minute: there
the bar is printed as a plain line at most every :data:`PLAIN_EVERY_S` seconds, and once
when it ends.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

from tqdm import tqdm

PLAIN_EVERY_S = 30.0
"""Seconds between the plain lines of a bar off a terminal."""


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
    :data:`PLAIN_EVERY_S` seconds and at the end."""
    stream = sys.stderr
    if _on_terminal(stream):
        return tqdm(file=stream, dynamic_ncols=True, **kwargs)
    return tqdm(
        file=_Lines(stream),
        mininterval=PLAIN_EVERY_S,
        maxinterval=PLAIN_EVERY_S,
        ncols=100,
        ascii=True,
        **kwargs,
    )


__all__ = ["PLAIN_EVERY_S", "progress_bar"]
