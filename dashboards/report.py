"""A static HTML report of one experiment, from stored results only (MLflow, Optuna).

``build_report`` writes ``DIR/index.html`` with PNG figures beside it and no external
resources, one section per kind of result the experiment holds: learning curves, the TPE
study's parallel coordinates and parameter importances, terminal states with KDE
marginals, box plots per configuration, an example trajectory, the Pareto front and its
table, and the test tables, each linked to its MLflow runs; for a population (PBT) study,
its members' schedules and lineage (:mod:`dashboards.population`).

It runs data -> figures -> page: :mod:`dashboards.data` reads the stores and shapes the
frames, :mod:`dashboards.figures` draws them, :mod:`dashboards.page` writes the HTML.
"""

from __future__ import annotations

from pathlib import Path

from dashboards.data import hacking_line, read_report_data
from dashboards.figures import PARALLEL_CMAP, parallel_figure, terminal_figure, write_figures
from dashboards.page import WORKFLOW_QUERY, experiment_url, render_page, run_url
from dashboards.population import add_sections, population_sections, read_population
from dashboards.study import load_study, study_storage
from studies.stores import open_tracking


def build_report(
    experiment: str,
    tracking_uri: str,
    out: Path,
    ui_url: str = "http://127.0.0.1:5000",
    smooth_episodes: int = 150,
    storage: str | None = None,
) -> Path:
    """Write the report; returns the path of ``index.html``.

    Everything is read before anything is written: a missing experiment, store or study is
    an error and ``out`` is left alone.

    Args:
        experiment: the MLflow experiment (a study's or grid's name).
        tracking_uri: the MLflow store, opened read-only.
        out: the report folder (created if missing).
        ui_url: the MLflow UI that the page's links point to.
        smooth_episodes: the moving-average window of the learning curves.
        storage: the Optuna storage (``--storage``); by default the trial runs' masked
            ``lander.optuna_storage`` tag, completed with this URL's password if masked.

    Raises:
        ValueError: the experiment does not exist or holds no runs that count.
        StudyError: a store cannot be opened (one line).
    """
    data = read_report_data(experiment, tracking_uri, storage, smooth_episodes)
    population = read_population(open_tracking(tracking_uri, create=False), data.experiment_id)
    out.mkdir(parents=True, exist_ok=True)
    figures = write_figures(data, out)
    page = render_page(data, figures, ui_url)
    if population is not None:  # a PBT study: its members' schedules and lineage
        page = add_sections(page, population_sections(population, out, data.experiment_id, ui_url))
    index = out / "index.html"
    index.write_text(page)
    return index


__all__ = [
    "PARALLEL_CMAP",
    "WORKFLOW_QUERY",
    "build_report",
    "experiment_url",
    "hacking_line",
    "load_study",
    "parallel_figure",
    "run_url",
    "study_storage",
    "terminal_figure",
]
