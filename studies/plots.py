"""Plots of studies: the parallel-coordinate plot of the trials (thesis Figures 4.3/4.4)."""

from __future__ import annotations

import warnings
from pathlib import Path

import optuna


def write_parallel_coordinates(study: optuna.Study, stem: Path) -> tuple[Path, Path]:
    """Write ``stem.png`` (matplotlib) and a self-contained ``stem.html`` (plotly)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from optuna.visualization import matplotlib as omp
    from optuna.visualization import plot_parallel_coordinate

    stem.parent.mkdir(parents=True, exist_ok=True)
    png, html = stem.with_suffix(".png"), stem.with_suffix(".html")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # optuna marks its matplotlib backend experimental
        ax = omp.plot_parallel_coordinate(study)
    ax.set_title(f"Parallel coordinates of study {study.study_name!r} (colour: loss)")
    figure = ax.get_figure()
    assert isinstance(figure, Figure)
    figure.set_size_inches(11, 5)
    figure.tight_layout()
    figure.savefig(png, dpi=110)
    fig = plot_parallel_coordinate(study)
    fig.write_html(html, include_plotlyjs=True, full_html=True)
    return png, html
