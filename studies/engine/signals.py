"""Ctrl-C, SIGTERM and SIGHUP stop a driver the same way: as a KeyboardInterrupt, whose
command then exits 128 + the signal (:func:`stop_status`: 130, 143, 129).

While :func:`stop_signals_raise` is active, the three raise KeyboardInterrupt in the main
thread, so that one ``except KeyboardInterrupt`` in the engine re-queues the running trials
whichever way the driver was stopped; :func:`stop_signals_ignored` keeps a second signal
from cutting that clean-up short.

Python runs a signal's handler in whatever code the main thread is in, and an exception
raised inside a finaliser or a weakref callback (SQLAlchemy's, MLflow's) is printed as
"Exception ignored" and dropped. So the handler also remembers the stop, and the engine's
loop calls :func:`raise_if_stopped` between units: a stop that was swallowed still stops.
A command that runs more than the engine (``lander reproduce`` tests and writes tables after
its sweeps) holds the same block around all of it and calls it once more at the end.
"""

from __future__ import annotations

import contextlib
import signal
import sys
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


_stopped = threading.Event()
"""Set by a stop signal's handler; cleared when the stop has been acted on."""

_last_signal: int = int(signal.SIGINT)
"""The signal that stopped the driver last (SIGINT until another one does)."""


def _remember(signum: int) -> None:
    global _last_signal
    _last_signal = int(signum)


def stop_status() -> int:
    """The exit status of a command that a stop ended: 128 + the signal, as a shell gives
    it and schedulers read it (Ctrl-C 130, SIGTERM 143, SIGHUP 129). Read once: the next
    stop is SIGINT's unless a signal says otherwise (a KeyboardInterrupt of the user's own
    code is a Ctrl-C)."""
    global _last_signal
    status, _last_signal = 128 + _last_signal, int(signal.SIGINT)
    return status


def _raise_interrupt(signum: int, frame: Any) -> None:
    _remember(signum)
    _stopped.set()
    raise KeyboardInterrupt


def raise_if_stopped() -> None:
    """Raise the KeyboardInterrupt of a stop signal whose own was swallowed (see the module
    docstring); does nothing when no stop is pending."""
    if _stopped.is_set():
        _stopped.clear()
        raise KeyboardInterrupt


def stop_acted_on() -> None:
    """The pending stop, if any, has reached its ``except KeyboardInterrupt``."""
    _stopped.clear()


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


@contextlib.contextmanager
def _stops_not_reported_as_ignored() -> Iterator[None]:
    """A remembered stop that a finaliser swallowed is not printed as "Exception ignored"
    with its traceback: it is acted on at the next turn. Anything else still is."""
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        if not (_stopped.is_set() and isinstance(unraisable.exc_value, KeyboardInterrupt)):
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


@contextlib.contextmanager
def stop_signals_raise() -> Iterator[None]:
    """SIGINT/SIGTERM/SIGHUP raise KeyboardInterrupt while the block runs, and are remembered
    for :func:`raise_if_stopped` (main thread only; installed after ``ray.init``, which sets
    handlers of its own)."""
    with (
        _handled((signal.SIGINT, *_STOP_SIGNALS), _raise_interrupt),
        _stops_not_reported_as_ignored(),
    ):
        yield


def _raise_sigint(signum: int, frame: Any) -> None:
    signal.raise_signal(signal.SIGINT)
    _remember(signum)  # after: the SIGINT's own handler may have noted SIGINT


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
    "raise_if_stopped",
    "stop_acted_on",
    "stop_signals_as_sigint",
    "stop_signals_ignored",
    "stop_signals_raise",
    "stop_status",
]
