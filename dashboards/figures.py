"""The report's figures: one function per figure, shaped data in, a matplotlib figure out.

:func:`write_figures` draws every figure that the report's data hold and saves each as a
PNG (matplotlib's Agg backend: no display needed) in the report folder.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dashboards.data import Curve, ReportData
from lander.vocabulary import FUEL, XY_POSITION, Z_VELOCITY
from studies.pareto import column_label

PARALLEL_CMAP = ("viridis", 0.0, 0.8)
"""Parallel coordinates: viridis cut before its pale yellow end, so that every line shows
on the white background (Optuna's own map, Blues, draws the worst trials white)."""
DPI = 100

#: File stems of the figures, in the order the page shows them (also their anchors).
LEARNING_CURVES = "learning_curves"
PARALLEL_COORDINATES = "parallel_coordinates"
IMPORTANCES = "importances"
TERMINAL_STATES = "terminal_states"
BOX_PLOTS = "box_plots"
TRAJECTORY = "trajectory"
PARETO = "pareto"
FIGURES = (
    LEARNING_CURVES,
    PARALLEL_COORDINATES,
    IMPORTANCES,
    TERMINAL_STATES,
    BOX_PLOTS,
    TRAJECTORY,
    PARETO,
)


def learning_curves_figure(curves: list[Curve], window: int) -> Figure:
    """Mean return over seeds with a one-std band, per configuration (Figure 4.7)."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for curve in curves:
        ax.plot(curve.episode, curve.mean, label=f"{curve.label} ({curve.seeds} seeds)")
        ax.fill_between(curve.episode, curve.mean - curve.std, curve.mean + curve.std, alpha=0.2)
    ax.set_xlabel("episode (end of the moving-average window)")
    ax.set_ylabel("episode return")
    ax.set_title(f"Learning curves: mean +/- std over seeds, {window}-episode moving average")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def parallel_figure(study: Any) -> Figure:
    """Optuna's parallel-coordinates plot with :data:`PARALLEL_CMAP` (Optuna's own map,
    Blues, draws the worst trials white on the white background)."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import ListedColormap
    from optuna.visualization import matplotlib as omp

    name, low, high = PARALLEL_CMAP
    cmap = ListedColormap(plt.get_cmap(name)(np.linspace(low, high, 256)), name="lander")

    ax = omp.plot_parallel_coordinate(study)
    fig: Any = ax.get_figure()
    for coll in ax.collections:
        if isinstance(coll, LineCollection):
            coll.set_cmap(cmap)
            if coll.colorbar is not None:
                coll.colorbar.update_normal(coll)
    fig.set_size_inches(11, 5)
    fig.tight_layout()
    return fig


def importances_figure(importances: dict[str, float]) -> Figure:
    """Horizontal bars of the parameter importances, the most important on top."""
    fig, ax = plt.subplots(figsize=(7, 1.6 + 0.4 * len(importances)))
    names = list(importances)[::-1]
    ax.barh(names, [importances[n] for n in names])
    ax.set_xlabel("importance (fANOVA)")
    ax.set_title("Parameter importances for the loss")
    fig.tight_layout()
    return fig


def terminal_figure(frame: pd.DataFrame, label: str) -> Figure:
    """Terminal xy-position against z-velocity with KDE marginals (Figure 4.11).

    The marginals share the main axes' scales and show no tick labels of their own, so
    that no labels overlap.
    """
    from matplotlib.ticker import MaxNLocator
    from scipy.stats import gaussian_kde

    x, y = frame[XY_POSITION].to_numpy(), frame[Z_VELOCITY].to_numpy()
    fig = plt.figure(figsize=(7, 7))
    grid = fig.add_gridspec(4, 4, hspace=0.08, wspace=0.08)
    main = fig.add_subplot(grid[1:, :3])
    top = fig.add_subplot(grid[0, :3], sharex=main)
    side = fig.add_subplot(grid[1:, 3], sharey=main)
    main.scatter(x, y, s=6, alpha=0.5)
    main.set_xlabel(f"terminal {column_label(XY_POSITION)}")
    main.set_ylabel(f"terminal {column_label(Z_VELOCITY)}")
    # No tick at the lower-left corner, where the x and y labels would meet.
    main.xaxis.set_major_locator(MaxNLocator(6, prune="lower"))
    main.yaxis.set_major_locator(MaxNLocator(8, prune="lower"))
    for data, ax, vertical in ((x, top, False), (y, side, True)):
        if np.ptp(data) > 0 and len(data) > 2:
            grid_pts = np.linspace(data.min(), data.max(), 200)
            dens = gaussian_kde(data)(grid_pts)
            if vertical:
                ax.plot(dens, grid_pts)
            else:
                ax.plot(grid_pts, dens)
        ax.tick_params(labelleft=False, labelbottom=False)
    top.set_ylabel("density", fontsize=8)
    side.set_xlabel("density", fontsize=8)
    top.set_title(f"Terminal states of {label}'s test episodes (KDE marginals)")
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.09, top=0.93)
    return fig


def box_plots_figure(tests: dict[str, pd.DataFrame]) -> Figure:
    """Fuel and terminal xy-position over each configuration's test episodes (Figure 5.8)."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    labels = list(tests)
    for ax, key in zip(axes, (FUEL, XY_POSITION), strict=True):
        ax.boxplot([f[key].to_numpy() for f in tests.values()])
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(column_label(key))
    fig.suptitle("Test episodes per configuration")
    fig.tight_layout()
    return fig


def trajectory_figure(traj: pd.DataFrame) -> Figure:
    """Position, velocity and commanded thrust of one test episode (Figures 4.12/4.13)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    panels = (
        ("r", "_m", "position (m)"),
        ("v", "_mps", "velocity (m/s)"),
        ("T", "_n", "commanded thrust (N)"),
    )
    for ax, (prefix, suffix, label) in zip(axes, panels, strict=True):
        for axis in "xyz":
            ax.plot(traj["t_s"], traj[f"{prefix}{axis}{suffix}"], label=axis)
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Example test trajectory")
    fig.tight_layout()
    return fig


def pareto_figure(frame: pd.DataFrame, front: pd.DataFrame) -> Figure:
    """The runs and their front over mean xy-position and mean z-velocity."""
    x, y = f"mean_{XY_POSITION}", f"mean_{Z_VELOCITY}"
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.scatter(frame[x], frame[y], s=12, color="0.6", label="runs")
    ax.scatter(front[x], front[y], s=20, color="tab:red", label="Pareto front")
    ax.set_xlabel(column_label(x))
    ax.set_ylabel(column_label(y))
    ax.set_title("Pareto front, shown over two of its objectives")
    ax.legend()
    fig.tight_layout()
    return fig


def save_png(fig: Figure, path: Path) -> Path:
    """Save ``fig`` as a PNG at ``path`` and close it (figures are not kept open)."""
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_figures(data: ReportData, out: Path) -> dict[str, Path]:
    """Draw every figure ``data`` has material for into ``out`` (an existing folder).

    Returns:
        The PNG of each figure drawn, by its stem (one of :data:`FIGURES`), in page order.
    """
    drawn: dict[str, Figure] = {}
    if data.curves:
        drawn[LEARNING_CURVES] = learning_curves_figure(data.curves, data.window)
    if data.study is not None:
        with warnings.catch_warnings():  # Optuna's plots are experimental
            warnings.simplefilter("ignore")
            drawn[PARALLEL_COORDINATES] = parallel_figure(data.study)
    if data.importances:
        drawn[IMPORTANCES] = importances_figure(data.importances)
    if data.tests:
        best = next(iter(data.tests))
        drawn[TERMINAL_STATES] = terminal_figure(data.tests[best], best)
        drawn[BOX_PLOTS] = box_plots_figure(data.tests)
    if data.trajectory is not None:
        drawn[TRAJECTORY] = trajectory_figure(data.trajectory)
    if data.pareto is not None:
        drawn[PARETO] = pareto_figure(data.pareto.frame, data.pareto.front)
    return {name: save_png(fig, out / f"{name}.png") for name, fig in drawn.items()}


__all__ = [
    "FIGURES",
    "PARALLEL_CMAP",
    "box_plots_figure",
    "importances_figure",
    "learning_curves_figure",
    "parallel_figure",
    "pareto_figure",
    "save_png",
    "terminal_figure",
    "trajectory_figure",
    "write_figures",
]
