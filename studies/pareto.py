"""Pareto selection of runs and its tables (thesis Table 6.2).

``pareto_front`` keeps the non-dominated rows: a row is dropped only if another row is at
least as good on every objective and strictly better on one, so identical rows are all
kept; a row with a NaN objective is never on the front (the result says how many).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

#: Metric name -> (table label, unit) for the terminal statistics recorded per seed run.
METRIC_LABELS = {
    "xy_position_m": ("xy-position", "m"),
    "xy_velocity_mps": ("xy-velocity", "m/s"),
    "z_velocity_mps": ("z-velocity", "m/s"),
    "fuel_kg": ("fuel", "kg"),
}


def pareto_front(
    df: pd.DataFrame, objectives: Sequence[str], maximize: Sequence[str] = ()
) -> pd.DataFrame:
    """The non-dominated rows of ``df`` over ``objectives`` (minimised unless in maximize).

    The returned frame's ``attrs["dropped_nan"]`` counts rows left out for NaN objectives.

    Raises:
        KeyError: for an objective that is not a column, listing the columns.
    """
    missing = [c for c in (*objectives, *maximize) if c not in df.columns]
    if missing:
        raise KeyError(f"objectives {missing} are not columns; available: {sorted(df.columns)}")
    if not objectives:
        raise ValueError("pareto_front needs at least one objective")
    values = df[list(objectives)].to_numpy(dtype=np.float64).copy()
    for j, name in enumerate(objectives):
        if name in maximize:
            values[:, j] = -values[:, j]
    valid = ~np.isnan(values).any(axis=1)
    v = values[valid]
    keep = np.ones(len(v), dtype=bool)
    for i in range(len(v)):
        no_worse = (v <= v[i]).all(axis=1)
        better = (v < v[i]).any(axis=1)
        if (no_worse & better).any():
            keep[i] = False
    front = df[valid][keep].copy()
    front.attrs["dropped_nan"] = int((~valid).sum())
    return front


def table_62(front: pd.DataFrame, metrics: Sequence[str] = tuple(METRIC_LABELS)) -> pd.DataFrame:
    """The front in the form of Table 6.2: Pre. Run, Init. Run, Seed, mean/max per metric."""
    cols: dict[str, pd.Series] = {}
    for key, label in (
        ("pretrain", "Pre. Run"),
        ("init", "Init. Run"),
        ("seed", "Seed"),
        ("trial", "Trial"),
    ):
        if key in front.columns:
            cols[label] = front[key]
    for metric in metrics:
        label, unit = METRIC_LABELS.get(metric, (metric, ""))
        for stat in ("mean", "max"):
            col = f"{stat}_{metric}"
            if col in front.columns:
                cols[f"{stat} {label} ({unit})" if unit else f"{stat} {label}"] = front[col]
    out = pd.DataFrame(cols)
    sort = [c for c in out.columns if c.startswith("mean")][:1]
    return out.sort_values(sort).reset_index(drop=True) if sort else out.reset_index(drop=True)


def write_table(table: pd.DataFrame, fmt: str, path: Path | None) -> str:
    """Render as md, csv, tex or html; write it to ``path`` when given."""
    if fmt == "md":
        text = table.to_markdown(index=False, floatfmt=".3f")
    elif fmt == "csv":
        text = table.to_csv(index=False)
    elif fmt == "tex":
        text = table.to_latex(index=False, float_format="%.3f")
    elif fmt == "html":
        text = table.to_html(index=False, float_format=lambda x: f"{x:.3f}")
    else:
        raise ValueError(f"--format {fmt!r}; allowed: md, csv, tex, html")
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return text


def plot_front(
    df: pd.DataFrame, front: pd.DataFrame, objectives: Sequence[str], path: Path
) -> Path:
    """Pairwise scatter of the objectives with the front highlighted (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(objectives)
    fig, axes = plt.subplots(k, k, figsize=(2.6 * k, 2.6 * k), squeeze=False)
    for i, yi in enumerate(objectives):
        for j, xj in enumerate(objectives):
            ax = axes[i][j]
            if i == j:
                ax.hist(df[xj].dropna(), bins=20, color="0.7")
                ax.hist(front[xj].dropna(), bins=20, color="tab:red", alpha=0.8)
            else:
                ax.scatter(df[xj], df[yi], s=8, color="0.6", label="all runs")
                ax.scatter(front[xj], front[yi], s=14, color="tab:red", label="Pareto front")
            if i == k - 1:
                ax.set_xlabel(xj, fontsize=8)
            if j == 0:
                ax.set_ylabel(yi, fontsize=8)
    axes[0][min(1, k - 1)].legend(fontsize=7)
    fig.suptitle(f"Pareto front: {len(front)} of {len(df)} runs")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


__all__ = ["METRIC_LABELS", "pareto_front", "plot_front", "table_62", "write_table"]
