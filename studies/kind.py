"""The contract between the study engine and a study kind.

The engine (:mod:`studies.engine`) owns what every kind shares: the Optuna storage and the
MLflow tracking store, the experiment and its artifact rule, Ray start-up, the driver
lease of an Optuna study, resume, progress, signals, and the loop that launches units of
work and waits for them. A kind says only what is its own:

- what its units of work are: :meth:`UnitKind.next_units` hands out :class:`Unit` values,
  each a plain function and its arguments that the engine runs as one Ray task;
- how to score and record a finished unit (:meth:`UnitKind.on_done`), and what a killed
  or stopped driver left behind (:meth:`BaseKind.recover`, called when the engine starts
  and again when it is stopped, after it cancelled the units in flight);
- where it stands (:meth:`UnitKind.progress`) and what it found (:meth:`BaseKind.summary`).

Three shapes of work fit it.

*Streaming units* (pruning, issue #14). A unit whose function is a generator function
yields reports while it runs and returns its result (``return value`` ends the generator).
The engine hands each report to :meth:`UnitKind.on_report` and cancels the unit when that
returns True; the kind then gets an :class:`Outcome` with ``cancelled`` set. Such units
run as Ray streaming generator tasks (``num_returns="streaming"``), not beside a reporter
actor: reports arrive in order and none is overwritten (an actor the driver polls keeps
only its last value), they wake the same ``ray.wait`` as finished units, no actor process
is started and killed per unit, and ``ray.cancel`` on the generator stops the task with
Ray's ``TaskCancelledError`` at its next step, so a unit can close what it opened in a
``finally``. The EQLM grid's pretraining unit streams its episode counts this way.

*Units that hold several trials* (populations, issue #15). :attr:`Unit.trials` names
every trial whose result the unit carries, and the kind maps the unit's result onto them;
the engine never assumes one trial per unit. Both directions are in use: a TPE trial is
several seed-batch units, and an EQLM cell unit is several cells.

*Kinds whose trial loop an external scheduler owns* (Ray Tune's PBT, issue #16). An
:class:`ExternalKind` runs its loop in :meth:`ExternalKind.run`. The engine still opens
its stores, creates its experiment, holds the lease (beating its heartbeat from a thread
while the kind's loop runs), starts Ray, turns Ctrl-C, SIGTERM and SIGHUP into a clean
stop, passes the CLI's progress callback on and returns the kind's summary to the CLI,
which read the spec; the kind submits and collects its own trials (through Tune),
reports progress through the callback, and makes its stored state consistent in
:meth:`BaseKind.recover`.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import optuna

    from studies.engine.context import Context


@dataclass(frozen=True)
class Progress:
    """Where a kind stands, for the CLI's progress bar (one bar per ``phase``)."""

    phase: str
    """What is being counted now: ``"sweep"``, ``"pretrain"``, ``"cells"``, ..."""
    done: int
    total: int
    unit: str = "unit"
    """What one count is (``"trial"``, ``"episode"``, ``"cell"``)."""
    label: str = ""
    """The bar's name (default: ``phase``)."""
    details: Mapping[str, str] = field(default_factory=dict)
    """Shown beside the bar (``running``, ``best``, ...)."""


ProgressFn = Callable[[Progress], None]


@dataclass(frozen=True, eq=False)
class Unit:
    """One unit of work: ``fn(*args)`` in one Ray task (compared by identity).

    ``fn`` must be a module-level function, so that it travels to any Ray node. A plain
    function returns the unit's result; a generator function streams reports (see the
    module docstring) and returns its result.
    """

    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()
    trials: tuple[Hashable, ...] = ()
    """The trials whose results this unit carries: several (a population, a batch of
    cells), one, or a part of one (one of a trial's seed batches)."""
    num_cpus: float = 1.0
    paced: bool = False
    """A streaming unit that waits at each report until the driver has read it, so that
    a cancel reaches it between two reports (in its computation or at a report), never
    while it records what it did after its last one."""

    @property
    def streaming(self) -> bool:
        """Whether the unit yields reports (it is a generator function)."""
        return inspect.isgeneratorfunction(self.fn)


@dataclass(frozen=True)
class Outcome:
    """How a unit ended: its result, the error that ended it, or a cancel by its kind."""

    value: Any = None
    error: BaseException | None = None
    cancelled: bool = False
    """The kind's :meth:`UnitKind.on_report` asked to cancel it (``value`` is set only if
    it finished before the cancel reached it)."""

    @property
    def reason(self) -> str | None:
        """The error as one line for a run tag (None when the unit did not fail)."""
        if self.error is None:
            return None
        lines = str(self.error).splitlines()
        return f"task failed: {type(self.error).__name__}: {(lines[-1] if lines else '')[:300]}"


class BaseKind(ABC):
    """What every study kind tells the engine (see the module docstring)."""

    name: str
    """The study's name: its MLflow experiment (and Optuna study, if it keeps one)."""
    tag: str
    """The experiment's ``lander.kind`` tag (``"tpe"``, ``"eqlm-grid"``, ...)."""
    storage_url: str | None = None
    """The spec's Optuna storage, if it names one (a CLI option overrides it)."""
    tracking_uri: str | None = None
    """The spec's MLflow tracking URI, if it names one (a CLI option overrides it)."""
    uses_storage: bool = False
    """Whether the kind keeps an Optuna storage (the engine opens it only then)."""
    writes: bool = True
    """False for a kind that only reads stored results: its tracking store is opened with
    ``create=False`` and its experiment is never created."""
    study: optuna.Study | None = None
    """An Optuna study the kind keeps, set in :meth:`open`: the engine holds its driver
    lease while it runs, so that a second driver is refused."""

    def check(self) -> None:
        """Refuse bad input (StudyError, one line) before any store is opened."""
        return None

    @abstractmethod
    def open(self, ctx: Context) -> None:
        """Load (or create) the kind's stored state from the stores the engine opened.

        Called before Ray starts; a stored state that cannot be resumed (a changed spec)
        is a one-line StudyError here, before anything is written.
        """

    def recover(self) -> int:
        """Make what a killed or stopped driver left consistent; return how many trials
        were marked interrupted and re-queued. The engine calls it when it starts and
        after it stopped (its units in flight are cancelled by then)."""
        return 0

    def nothing_to_run(self) -> bool:
        """Whether the study is complete already (the engine then starts no Ray)."""
        return False

    @abstractmethod
    def summary(self) -> Any:
        """What the run found and where it is stored (returned by the engine)."""


class UnitKind(BaseKind):
    """A kind whose units the engine launches and collects."""

    @abstractmethod
    def next_units(self) -> list[Unit]:
        """The next units to launch now; ``[]`` when none can start before a unit in
        flight ends. The engine asks again until it gets ``[]``, and the study is over
        when it gets ``[]`` with no unit in flight."""

    def on_report(self, unit: Unit, report: Any) -> bool:
        """A report a streaming unit yielded; return True to cancel the unit."""
        return False

    def to_cancel(self) -> list[Unit]:
        """Other units in flight to cancel now (e.g. the rest of a pruned trial); the
        engine asks after every report and every ended unit, and cancels each once."""
        return []

    @abstractmethod
    def on_done(self, unit: Unit, outcome: Outcome) -> None:
        """Score and record a unit that ended (finished, failed or cancelled)."""

    def progress(self) -> Progress | None:
        """Where the kind stands (None: nothing to show)."""
        return None


class ExternalKind(BaseKind):
    """A kind whose trial loop another scheduler owns (e.g. Ray Tune, issue #16)."""

    @abstractmethod
    def run(self, ctx: Context, progress: ProgressFn | None) -> None:
        """Run the trial loop to its end; Ray is up and the stop signals raise
        KeyboardInterrupt in here (clean up in ``finally``, then let it propagate)."""


__all__ = ["BaseKind", "ExternalKind", "Outcome", "Progress", "ProgressFn", "Unit", "UnitKind"]
