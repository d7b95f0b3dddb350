"""What a reproduction runner is given (:class:`RunContext`) and hands back
(:class:`Reproduction`: our rows and how they were made)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from studies.kind import Progress, ProgressFn
from studies.reproduce.table import Measured


@dataclass(frozen=True)
class Reproduction:
    """Our side of one thesis table, before its provenance is added."""

    table_id: str
    measured: tuple[Measured, ...]
    seeds: str
    """The seeds behind the rows, in words (``0-7``, or why there are none)."""
    budget: str
    """What ran, e.g. ``33 of the 33 initial conditions``."""
    notes: tuple[str, ...] = ()
    """How the rows were made, one line each (printed under the table)."""
    preamble: str = ""
    """Markdown shown before the test table (the hyperparameters a search chose)."""
    heading: str | None = None
    """The section's heading, when the section is not ``table_id``'s own (Table 4.3's
    section shows the chosen agents' tests beside Table 4.4)."""
    stored: bool = True
    """Its work is kept in the stores and read back by a rerun (False: computed afresh
    each time, as a timing)."""
    front: str | None = None
    """For a table of a Pareto front, the statistic its objectives are of (``mean``,
    ``max``): the section then compares the two fronts as fronts."""


@dataclass(frozen=True)
class RunContext:
    """What a runner is given."""

    scale: str
    """``full``, ``reduced`` or ``smoke``."""
    stores: Path
    """The folder of the stores of this scale (``OUT/stores/<scale>``: ``optuna.db``,
    ``mlflow.db``, checkpoints, the demonstration file), shared by every ID at that scale,
    each ID under experiments of its own; rerunning a command resumes from it."""
    ray_address: str | None = None
    """A Ray cluster to join (None: a local Ray, started only when there is work)."""
    progress: ProgressFn | None = None

    def report(self, phase: str, done: int, total: int, unit: str = "unit") -> None:
        """Tell the progress callback, if any."""
        if self.progress is not None:
            self.progress(Progress(phase, done, total, unit))

    def staged(self, stage: str) -> ProgressFn | None:
        """The progress callback for one stage of a result's work: its bars are named
        ``STAGE: PHASE`` and start afresh (a result that runs several studies one after
        another shows one bar each). The engine's ``best`` is left out: a reproduction's
        study mixes columns that its table scores by different rules."""
        progress = self.progress
        if progress is None:
            return None

        def staged(p: Progress) -> None:
            details = {k: v for k, v in p.details.items() if k != "best"}
            label = f"{stage}: {p.label or p.phase}" if stage else p.label
            progress(replace(p, phase=f"{stage}/{p.phase}", label=label, details=details))

        return staged


Runner = Callable[[RunContext], Reproduction]
"""Runs one ID: a module-level function that every runner module registers in its
``RUNNERS``."""


__all__ = ["Reproduction", "RunContext", "Runner"]
