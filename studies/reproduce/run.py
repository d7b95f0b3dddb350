"""Running one ID of the catalogue: its runner, the timing, the provenance, the table.

A runner takes a :class:`RunContext` (the scale, the folder of its stores, the Ray to
use, a progress callback) and returns a :class:`Reproduction`. Runners whose work trains
agents run it through the study engine, with the engine's stores under
``RunContext.stores``, so that a killed ``lander reproduce`` resumes where it stopped.
"""

from __future__ import annotations

import time
from pathlib import Path

from studies.reproduce import eqlm_tables, eqlm_timing, training
from studies.reproduce.catalogue import CATALOGUE, SCALES
from studies.reproduce.demonstrations import run_table_5_2
from studies.reproduce.provenance import git_commit, machine_description
from studies.reproduce.result import Reproduction, RunContext, Runner
from studies.reproduce.table import Provenance, comparison_markdown
from studies.reproduce.thesis import thesis_data

RUNNERS: dict[str, Runner] = {
    "5.2": run_table_5_2,
    **training.RUNNERS,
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


def output_name(result_id: str) -> str:
    """The file an ID's table is written to: ``table_5.2.md`` (``figure_6.10.md``)."""
    is_figure = any(f.id == result_id for f in thesis_data().figures)
    return f"{'figure' if is_figure else 'table'}_{result_id}.md"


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
        (the markdown section, our rows).
    """
    check_wired(result_id, context.scale)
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
    )
    table = thesis_data().table(result.table_id)
    return comparison_markdown(table, result.measured, provenance, result.notes), result


__all__ = [
    "RUNNERS",
    "NotWiredError",
    "RunContext",
    "Runner",
    "check_wired",
    "output_name",
    "reproduce",
    "stores_folder",
]
