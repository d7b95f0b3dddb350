"""Ctrl-C, SIGTERM and SIGHUP stop a driver the same way: as a KeyboardInterrupt.

While :func:`stop_signals_raise` is active, SIGTERM and SIGHUP raise KeyboardInterrupt in
the main thread, so that one ``except KeyboardInterrupt`` in the engine re-queues the
running trials whichever way the driver was stopped; :func:`stop_signals_ignored` keeps a
second signal from cutting that clean-up short.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any


class SweepInterrupted(KeyboardInterrupt):
    """The driver was stopped (Ctrl-C, SIGTERM, SIGHUP) after marking its trials."""

    def __init__(self, interrupted: int) -> None:
        super().__init__(interrupted)
        self.interrupted = interrupted


_STOP_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name)
)


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def _handled(signals: tuple[int, ...], handler: Any) -> Iterator[None]:
    """``handler`` for ``signals`` while the block runs, the old ones restored after (main
    thread only: elsewhere Python cannot set handlers, and the block runs as it is)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, previous in old.items():
            signal.signal(s, previous)


def stop_signals_raise() -> contextlib.AbstractContextManager[None]:
    """SIGTERM/SIGHUP raise KeyboardInterrupt while the block runs (main thread only;
    installed after ``ray.init``, which sets handlers of its own)."""
    return _handled(_STOP_SIGNALS, _raise_interrupt)


def _raise_sigint(signum: int, frame: Any) -> None:
    signal.raise_signal(signal.SIGINT)


def stop_signals_as_sigint() -> contextlib.AbstractContextManager[None]:
    """SIGTERM/SIGHUP raise SIGINT while the block runs: for a block that stops cleanly on
    SIGINT by itself (Ray Tune saves its experiment state and returns), so that every stop
    takes that path instead of a KeyboardInterrupt through the middle of its loop."""
    return _handled(_STOP_SIGNALS, _raise_sigint)


def stop_signals_ignored() -> contextlib.AbstractContextManager[None]:
    """A second Ctrl-C/SIGTERM does not cut the clean-up short."""
    return _handled((signal.SIGINT, *_STOP_SIGNALS), signal.SIG_IGN)


__all__ = [
    "SweepInterrupted",
    "stop_signals_as_sigint",
    "stop_signals_ignored",
    "stop_signals_raise",
]
