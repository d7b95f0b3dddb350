"""Running one ID of the catalogue: its runner, the timing, the provenance, the table.

A runner takes a :class:`RunContext` (the scale, the folder of its stores, the Ray to
use, a progress callback) and returns a :class:`Reproduction`. Runners whose work trains
agents run it through the study engine, with the engine's stores under
``RunContext.stores``, so that a killed ``lander reproduce`` resumes where it stopped.
"""

from __future__ import annotations

import time
from pathlib import Path

from studies.reproduce import eqlm_tables, eqlm_timing, searches, training
from studies.reproduce.catalogue import CATALOGUE, SCALES
from studies.reproduce.demonstrations import run_table_5_2
from studies.reproduce.provenance import git_commit, machine_description
from studies.reproduce.result import Reproduction, RunContext, Runner
from studies.reproduce.table import (
    Provenance,
    comparison_markdown,
    figure_markdown,
    scale_suffix,
)
from studies.reproduce.thesis import thesis_data

RUNNERS: dict[str, Runner] = {
    "5.2": run_table_5_2,
    **training.RUNNERS,
    **searches.RUNNERS,
    **eqlm_tables.RUNNERS,
    **eqlm_timing.RUNNERS,
}
"""The IDs that run today, from each runner module's own ``RUNNERS``."""


class NotWiredError(ValueError):
    """An ID of the catalogue that has no runner yet."""


def check_wired(result_id: str, scale: str) -> None:
    """Refuse an unknown ID or scale, or an ID without a runner, before any work."""
    if result_id not in CATALOGUE:
        raise ValueError(f"ID {result_id!r} is unknown; allowed: {', '.join(CATALOGUE)}")
    if scale not in SCALES:
        raise ValueError(f"--scale {scale!r} is unknown; allowed: {', '.join(SCALES)}")
    if result_id not in RUNNERS:
        raise NotWiredError(
            f"{result_id} is not wired yet (it needs the study engine); wired so far: "
            f"{', '.join(RUNNERS)}"
        )


def is_figure(result_id: str) -> bool:
    """Whether ``result_id`` is a figure of the thesis (a statement, no numbers)."""
    return any(f.id == result_id for f in thesis_data().figures)


def output_name(result_id: str) -> str:
    """The file an ID's table is written to: ``table_5.2.md`` (``figure_6.10.md``)."""
    return f"{'figure' if is_figure(result_id) else 'table'}_{result_id}.md"


def stores_folder(out: Path, scale: str) -> Path:
    """Where ``lander reproduce ID --scale S --out OUT`` keeps its stores: one folder per
    scale, shared by the IDs (Table 6.3 continues the grid of Table 6.2)."""
    return out / "stores" / scale


def reproduce(result_id: str, context: RunContext, command: str) -> tuple[str, Reproduction]:
    """Run ``result_id`` at ``context.scale`` and return its markdown beside the thesis's.

    Args:
        result_id: an ID of :data:`CATALOGUE` with a runner.
        context: the scale, stores, Ray and progress of the run.
        command: the command line that asked for it, for the provenance.

    Returns:
        (the markdown section, our rows). A figure's runner returns a
        :class:`~studies.reproduce.eqlm_timing.FigureReproduction`, written by
        :func:`figure_markdown` beside the thesis's statement; a table's rows are written
        by :func:`comparison_markdown` beside the thesis's table.
    """
    check_wired(result_id, context.scale)
    continued = context.stores.is_dir() and any(context.stores.iterdir())
    started = time.perf_counter()
    result = RUNNERS[result_id](context)
    provenance = Provenance(
        command=command,
        commit=git_commit(),
        scale=context.scale,
        seeds=result.seeds,
        budget=result.budget,
        wall_time_s=time.perf_counter() - started,
        machine=machine_description(),
        continued=continued and result.stored,
    )
    if is_figure(result.table_id):
        if not isinstance(result, eqlm_timing.FigureReproduction):
            raise TypeError(f"the runner of figure {result.table_id} returned no figure")
        figure = thesis_data().figure(result.table_id)
        return figure_markdown(figure, result.figure, provenance, result.notes), result
    table = thesis_data().table(result.table_id)
    text = comparison_markdown(table, result.measured, provenance, result.notes)
    if result.heading is not None:  # a section of its own that shows another table's tests
        _, body = text.split("\n", 1)
        tested = f"The chosen agents tested, beside the thesis's Table {table.id}:"
        heading = f"{result.heading}{scale_suffix(context.scale)}"
        text = f"## {heading}\n\n{result.preamble}\n\n{tested}\n{body}"
    return text, result


__all__ = [
    "RUNNERS",
    "NotWiredError",
    "RunContext",
    "Runner",
    "check_wired",
    "is_figure",
    "output_name",
    "reproduce",
    "stores_folder",
]
