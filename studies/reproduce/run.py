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
from studies.reproduce.catalogue import CATALOGUE, check_request, study_name, upstream
from studies.reproduce.demonstrations import DEMO_FILE, run_table_5_2
from studies.reproduce.provenance import arithmetic, git_commit, machine_description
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


def check_wired(result_id: str, scale: str) -> None:
    """Refuse an unknown ID or scale, or an ID without a runner, before any work."""
    check_request(result_id, scale)
    if result_id not in RUNNERS:  # a catalogue entry added without its runner
        raise RuntimeError(f"{result_id} has no runner in studies.reproduce.run.RUNNERS")


def held_work(result_id: str, stores: Path) -> bool:
    """Whether ``stores`` already hold runs of ``result_id``'s experiments or of those of
    an ID it builds on, or the demonstration file that one of them trains from: work that
    this command reads back or continues, so that its wall time is not the work's."""
    ids = (*upstream(result_id), result_id)
    if any(CATALOGUE[i].demonstrations for i in ids) and (stores / DEMO_FILE).is_file():
        return True
    db = stores / "mlflow.db"
    if not db.is_file():  # never create a store to look into it
        return False
    from mlflow.tracking import MlflowClient

    from studies.stores import default_tracking_uri

    client = MlflowClient(default_tracking_uri(stores))
    names = [study_name(i) for i in ids]
    return any(
        client.search_runs([experiment.experiment_id], max_results=1)
        for experiment in client.search_experiments()
        if any(experiment.name == n or experiment.name.startswith(f"{n}-") for n in names)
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
    continued = held_work(result_id, context.stores)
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
        numerics=arithmetic(context.stores, f"{study_name(result_id)}-", context.scale),
        continued=continued and result.stored,
    )
    if is_figure(result.table_id):
        if not isinstance(result, eqlm_timing.FigureReproduction):
            raise TypeError(f"the runner of figure {result.table_id} returned no figure")
        figure = thesis_data().figure(result.table_id)
        return figure_markdown(figure, result.figure, provenance, result.notes), result
    table = thesis_data().table(result.table_id)
    text = comparison_markdown(table, result.measured, provenance, result.notes, result.front)
    if result.heading is not None:  # a section of its own that shows another table's tests
        _, body = text.split("\n", 1)
        tested = f"The chosen agents tested, beside the thesis's Table {table.id}:"
        heading = f"{result.heading}{scale_suffix(context.scale)}"
        text = f"## {heading}\n\n{result.preamble}\n\n{tested}\n{body}"
    return text, result


__all__ = [
    "RUNNERS",
    "RunContext",
    "Runner",
    "check_wired",
    "held_work",
    "is_figure",
    "output_name",
    "reproduce",
    "stores_folder",
]
