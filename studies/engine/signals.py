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
def stop_signals_raise() -> Iterator[None]:
    """SIGTERM/SIGHUP raise KeyboardInterrupt while the block runs (main thread only;
    installed after ``ray.init``, which sets handlers of its own)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _raise_interrupt) for s in _STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def _raise_sigint(signum: int, frame: Any) -> None:
    signal.raise_signal(signal.SIGINT)


@contextlib.contextmanager
def stop_signals_as_sigint() -> Iterator[None]:
    """SIGTERM/SIGHUP raise SIGINT while the block runs: for a block that stops cleanly on
    SIGINT by itself (Ray Tune saves its experiment state and returns), so that every stop
    takes that path instead of a KeyboardInterrupt through the middle of its loop."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _raise_sigint) for s in _STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def stop_signals_ignored() -> Iterator[None]:
    """A second Ctrl-C/SIGTERM does not cut the clean-up short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stops = (signal.SIGINT, *_STOP_SIGNALS)
    old = {s: signal.signal(s, signal.SIG_IGN) for s in stops}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


__all__ = [
    "SweepInterrupted",
    "stop_signals_as_sigint",
    "stop_signals_ignored",
    "stop_signals_raise",
]
