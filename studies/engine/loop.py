"""The engine: one driver runs one study kind to its end (see :mod:`studies.kind`).

Everything that can fail is opened before any work starts: the kind's own checks, the
Ray address (a probe: reachable, and answering as a Ray head), the Optuna storage, the
tracking store, then the kind's stored state (a changed spec or a study another driver
holds is refused here) and its experiment. :meth:`Engine.run` takes the study's lease
(for a kind with an Optuna study), lets the kind recover what a killed driver left, and
starts Ray only when there is work.
The loop then keeps launching the units the kind hands out, hands each report of a
streaming unit to the kind (cancelling the unit when the kind says so) and each ended
unit to the kind, and reports progress. Ctrl-C, SIGTERM and SIGHUP stop it the same way:
its units are cancelled, the kind marks its running trials as a killed driver's would be
on resume, and :class:`SweepInterrupted` says how many.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from studies.driver_lease import HEARTBEAT_S, Lease
from studies.engine.context import Context
from studies.engine.ray_runtime import Done, Launcher, ensure_ray, probe_address
from studies.engine.signals import (
    SweepInterrupted,
    raise_if_stopped,
    stop_acted_on,
    stop_signals_ignored,
    stop_signals_raise,
)
from studies.kind import BaseKind, ExternalKind, Outcome, ProgressFn, Unit, UnitKind
from studies.stores import default_storage, default_tracking_uri, open_storage, open_tracking


@dataclass
class SweepOptions:
    """What the command line sets for a study (each overrides the spec's own)."""

    n_trials: int | None = None
    """The trial count of a TPE or grid study."""
    storage: str | None = None
    tracking_uri: str | None = None
    ray_address: str | None = None
    root: Path = Path("runs")
    """Where default storages live."""


@dataclass(eq=False)
class _Running:
    """A unit in flight, and whether its kind asked to cancel it."""

    unit: Unit
    cancel_asked: bool = False


class Engine:
    """Runs one study kind; see the module docstring."""

    def __init__(self, kind: BaseKind, options: SweepOptions) -> None:
        self.kind = kind
        self.ray_address = options.ray_address
        kind.check()
        probe_address(self.ray_address)  # seconds; Ray itself starts only when there is work
        storage_url = None
        storage = None
        if kind.uses_storage:
            storage_url = options.storage or kind.storage_url or default_storage(options.root)
            storage = open_storage(storage_url)
        tracking_uri = (
            options.tracking_uri or kind.tracking_uri or default_tracking_uri(options.root)
        )
        client = open_tracking(tracking_uri, create=kind.writes)
        self.context = Context(
            kind.name,
            kind.tag,
            options.root,
            tracking_uri,
            client,
            storage_url,
            storage,
            self.ray_address,
        )
        kind.open(self.context)  # refuses a changed spec or a held study
        self.launcher = Launcher()
        self.running: dict[Any, _Running] = {}
        """The units in flight, by their Ray refs."""
        self.interrupted: int | None = None
        """Trials marked interrupted when the engine was stopped (None: not stopped)."""
        self.lease: Lease | None = None

    def run(self, progress: ProgressFn | None = None) -> Any:
        """Run the kind to its end and return its summary (see the module docstring)."""
        kind = self.kind
        self.lease = Lease.acquire(kind.study) if kind.study is not None else None
        started_ray = False
        try:
            kind.recover()
            if kind.nothing_to_run():
                return kind.summary()
            started_ray = ensure_ray(self.ray_address)
            with stop_signals_raise():
                try:
                    if isinstance(kind, ExternalKind):
                        with _heartbeat(self.lease):
                            kind.run(self.context, progress)
                    else:
                        assert isinstance(kind, UnitKind)
                        self._loop(kind, progress)
                    raise_if_stopped()  # a stop swallowed on the way still stops
                except KeyboardInterrupt:
                    stop_acted_on()
                    with stop_signals_ignored():
                        self._cancel_all()
                        self.interrupted = kind.recover()
                        raise SweepInterrupted(self.interrupted) from None
                except BaseException:
                    self._cancel_all()  # a kind that failed leaves no task running
                    raise
                return kind.summary()
        finally:
            if self.lease is not None:
                self.lease.release()
            if started_ray and self.interrupted is not None:
                import ray

                ray.shutdown()

    def submit(self, unit: Unit) -> Any:
        """Start one unit now and track it; returns its Ray ref."""
        ref = self.launcher.submit(unit)
        self.running[ref] = _Running(unit)
        return ref

    def _loop(self, kind: UnitKind, progress: ProgressFn | None) -> None:
        import ray

        while True:
            if self.lease is not None:
                self.lease.refresh()
            # A driver whose study was taken over finishes its running units only.
            while not (self.lease is not None and self.lease.lost):
                units = kind.next_units()
                if not units:
                    break
                for unit in units:
                    self.submit(unit)
            shown = kind.progress()
            if progress is not None and shown is not None:
                progress(shown)
            if not self.running:
                return
            ready, _ = ray.wait(list(self.running), num_returns=1, timeout=HEARTBEAT_S)
            raise_if_stopped()
            for ref in ready:
                running = self.running[ref]
                if running.unit.streaming:
                    self._next_item(kind, ref, running)
                else:
                    self._end(kind, ref, running, self._get(ref))

    @staticmethod
    def _get(ref: Any) -> Outcome:
        import ray

        try:
            return Outcome(value=ray.get(ref))
        except Exception as exc:  # a task that crashed fails its unit, not the study
            return Outcome(error=exc)

    def _next_item(self, kind: UnitKind, ref: Any, running: _Running) -> None:
        """Take one item from a streaming unit: a report, its result, or its error."""
        try:
            item_ref = next(ref)
        except StopIteration:  # ended without a result: only after a cancel or crash
            error = None if running.cancel_asked else RuntimeError("the unit ended early")
            self._end(kind, ref, running, Outcome(error=error))
            return
        got = self._get(item_ref)
        if got.error is not None:
            self._end(kind, ref, running, got)
        elif isinstance(got.value, Done):
            self._end(kind, ref, running, Outcome(value=got.value.value))
        elif not running.cancel_asked and kind.on_report(running.unit, got.value):
            running.cancel_asked = True
            self.launcher.cancel(ref, force=False)  # stops at its next step; ``finally`` runs
        self._cancel_asked(kind)

    def _cancel_asked(self, kind: UnitKind) -> None:
        """Cancel the units in flight the kind names in :meth:`UnitKind.to_cancel`."""
        wanted = {id(u) for u in kind.to_cancel()}
        for ref, running in self.running.items():
            if id(running.unit) in wanted and not running.cancel_asked:
                running.cancel_asked = True
                self.launcher.cancel(ref, force=False)

    def _end(self, kind: UnitKind, ref: Any, running: _Running, outcome: Outcome) -> None:
        del self.running[ref]
        if running.cancel_asked:  # Ray's TaskCancelledError is the cancel, not a failure
            error = None if _is_cancel(outcome.error) else outcome.error
            outcome = Outcome(value=outcome.value, error=error, cancelled=True)
        kind.on_done(running.unit, outcome)
        self._cancel_asked(kind)

    def _cancel_all(self) -> None:
        """Kill the tasks of every unit in flight (the driver is stopping)."""
        for ref in self.running:
            self.launcher.cancel(ref, force=True)
        self.running.clear()


@contextlib.contextmanager
def _heartbeat(lease: Lease | None) -> Iterator[None]:
    """Keep the lease fresh from a thread while a loop the engine does not own runs."""
    if lease is None:
        yield
        return
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(HEARTBEAT_S / 2):
            lease.refresh()

    thread = threading.Thread(target=beat, name="lease-heartbeat", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def _is_cancel(error: BaseException | None) -> bool:
    import ray

    return error is None or isinstance(error, ray.exceptions.TaskCancelledError)


__all__ = ["Engine", "SweepInterrupted", "SweepOptions"]
