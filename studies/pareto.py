"""The Pareto front of an experiment's runs, and its table (thesis Table 6.2 form).

One definition, used by ``lander pareto`` and the HTML report alike:

- which runs count (:func:`counted_runs`): seed runs of COMPLETE trials and finished grid
  cells; never a run of a failed, diverged or interrupted trial, nor an orphan (a seed run
  whose parent trial run is not FINISHED);
- the default objectives (:data:`DEFAULT_OBJECTIVES`, all minimised): mean and max of the
  terminal xy-position, xy-velocity and z-velocity;
- the table (:func:`front_table`): the run id, the configuration (trial and seed, or
  pretraining run, initialisation and seed), then mean and max of each terminal state,
  sorted by the first objective (ties by run id).

``pareto_front`` keeps the non-dominated rows: a row is dropped only if another row is at
least as good on every objective and strictly better on one, so identical rows are all
kept; a row with a NaN objective is never on the front (the result says how many).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander.vocabulary import (
    FUEL,
    RUN_CELL,
    RUN_SEED,
    RUN_TRIAL,
    TAG_DIVERGED,
    TAG_INIT,
    TAG_INTERRUPTED,
    TAG_KIND,
    TAG_PARENT,
    TAG_PRETRAIN,
    TAG_SEED,
    TAG_STATE,
    TAG_TRIAL,
    TERMINAL_LABELS,
    TEST_PREFIX,
    XY_POSITION,
    XY_VELOCITY,
    Z_VELOCITY,
)

#: Metric name -> (table label, unit) for the terminal statistics recorded per seed run.
METRIC_LABELS = TERMINAL_LABELS
#: Short names accepted by ``--objectives`` (``mean_xy_pos`` = ``mean_xy_position_m``).
ALIASES = {"xy_pos": XY_POSITION, "xy_vel": XY_VELOCITY, "z_vel": Z_VELOCITY, "fuel": FUEL}
#: The objectives of the front unless told otherwise (all minimised): mean and max of the
#: terminal xy-position, xy-velocity and z-velocity (thesis Table 6.2).
DEFAULT_OBJECTIVES = tuple(
    f"{stat}_{key}" for key in (XY_POSITION, XY_VELOCITY, Z_VELOCITY) for stat in ("mean", "max")
)
TABLE_TITLE = "Pareto front (Table 6.2 form)"
RUN_ID = "Run ID"
#: Configuration column of :func:`runs_frame` -> (its run tag, its label in the table).
CONFIG_COLUMNS = {
    "trial": (TAG_TRIAL, "Trial"),
    "pretrain": (TAG_PRETRAIN, "Pre. Run"),
    "init": (TAG_INIT, "Init. Run"),
    "seed": (TAG_SEED, "Seed"),
}
_STATS = ("mean", "max", "min", "std")
_TRIAL_RUNS = f"tags.`{TAG_KIND}` = '{RUN_TRIAL}'"


def objective_name(name: str) -> str:
    """The column of an objective: ``max_z_vel`` -> ``max_z_velocity_mps``."""
    stat, _, rest = name.strip().partition("_")
    return f"{stat}_{ALIASES.get(rest, rest)}" if stat in _STATS else name.strip()


def parse_objectives(text: str) -> list[str]:
    """Comma-separated objective names as columns (duplicates dropped, order kept)."""
    names = [objective_name(o) for o in text.split(",") if o.strip()]
    return list(dict.fromkeys(names))


def column_label(column: str) -> str:
    """A readable label of a metric column: ``mean_xy_position_m`` -> ``mean xy-position (m)``."""
    stat, _, rest = column.partition("_")
    if stat in _STATS and rest in METRIC_LABELS:
        label, unit = METRIC_LABELS[rest]
        return f"{stat} {label} ({unit})"
    if column in METRIC_LABELS:
        label, unit = METRIC_LABELS[column]
        return f"{label} ({unit})"
    return column.replace("_", " ")


# ---------------------------------------------------------------- which runs count


def _interrupted(tags: dict[str, str]) -> bool:
    return tags.get(TAG_INTERRUPTED, "").lower() not in ("", "false", "0")


def _search(client: Any, experiment_id: str, query: str) -> list[Any]:
    from mlflow.exceptions import MlflowException

    runs: list[Any] = []
    token = None
    while True:
        try:
            page = client.search_runs([experiment_id], query, max_results=5000, page_token=token)
        except MlflowException as exc:
            first = str(exc.message).strip().splitlines()
            raise ValueError(
                f"--filter: MLflow rejects the query {query!r}: {first[0] if first else exc}"
            ) from None
        runs.extend(page)
        token = page.token
        if not token:
            return runs


def counted_runs(client: Any, experiment_id: str, filter_string: str | None = None) -> list[Any]:
    """The runs that results are made of: seed runs of COMPLETE trials and finished cells.

    Left out: runs that did not finish (failed, diverged, killed), runs tagged
    ``lander.interrupted``, and orphans: seed runs whose parent trial run is not FINISHED
    (a failed or interrupted trial, or one still running). ``filter_string`` (MLflow
    filter syntax) narrows the seed and cell runs further.

    Raises:
        ValueError: for a filter MLflow cannot parse (one line naming ``--filter``).
    """
    extra = f" and {filter_string}" if filter_string else ""
    trials = {r.info.run_id: r for r in _search(client, experiment_id, _TRIAL_RUNS)}
    out = []
    for kind in (RUN_SEED, RUN_CELL):
        for run in _search(client, experiment_id, f"tags.`{TAG_KIND}` = '{kind}'{extra}"):
            tags = run.data.tags
            if run.info.status != "FINISHED" or _interrupted(tags):
                continue
            if tags.get(TAG_DIVERGED, "").lower() == "true":
                continue
            if kind == RUN_SEED:
                parent = trials.get(tags.get(TAG_PARENT, ""))
                if parent is None or parent.info.status != "FINISHED":
                    continue
                if _interrupted(parent.data.tags):
                    continue
                if parent.data.tags.get(TAG_STATE, "COMPLETE") != "COMPLETE":
                    continue
            out.append(run)
    return out


def counted_trials(client: Any, experiment_id: str) -> list[Any]:
    """The trial runs of COMPLETE trials (FINISHED, not interrupted)."""
    return [
        r
        for r in _search(client, experiment_id, _TRIAL_RUNS)
        if r.info.status == "FINISHED"
        and not _interrupted(r.data.tags)
        and r.data.tags.get(TAG_STATE, "COMPLETE") == "COMPLETE"
    ]


def uncounted_trials(client: Any, experiment_id: str) -> list[Any]:
    """The trial runs :func:`counted_trials` leaves out: running, stopped (KILLED, a
    paused population member), failed or interrupted."""
    counted = {r.info.run_id for r in counted_trials(client, experiment_id)}
    return [r for r in _search(client, experiment_id, _TRIAL_RUNS) if r.info.run_id not in counted]


def runs_frame(runs: Sequence[Any]) -> pd.DataFrame:
    """One row per run: ``run_id``, the configuration tags (``trial``, ``seed``,
    ``pretrain``, ``init``) and every ``test_*`` metric without its prefix."""
    rows = []
    for run in runs:
        tags = run.data.tags
        row: dict[str, Any] = {"run_id": run.info.run_id}
        for column, (tag, _) in CONFIG_COLUMNS.items():
            value = tags.get(tag)
            if value is not None:
                row[column] = int(value) if value.lstrip("-").isdigit() else value
        for key, value in run.data.metrics.items():
            if key.startswith(TEST_PREFIX):
                row[key.removeprefix(TEST_PREFIX)] = value
        rows.append(row)
    return pd.DataFrame(rows)


def config_label(row: Any) -> str:
    """A run's configuration in words: ``trial 3``, ``member 3`` (of a population) or
    ``pretrain 1, init 0``."""
    if "member" in row and pd.notna(row["member"]):
        return f"member {row['member']}"
    if "trial" in row and pd.notna(row["trial"]):
        return f"trial {row['trial']}"
    return f"pretrain {row['pretrain']}, init {row['init']}"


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


def front_table(
    front: pd.DataFrame,
    objectives: Sequence[str] = DEFAULT_OBJECTIVES,
    maximize: Sequence[str] = (),
) -> pd.DataFrame:
    """The front as a table: run id, configuration, mean and max of each terminal state
    (and any other objective), sorted by the first objective (best first), ties by run id.
    """
    ordered = front.copy()
    if objectives and objectives[0] in ordered.columns:
        ordered = ordered.sort_values(
            [objectives[0], "run_id"], ascending=[objectives[0] not in maximize, True]
        )
    elif "run_id" in ordered.columns:
        ordered = ordered.sort_values("run_id")
    cols: dict[str, Any] = {}
    if "run_id" in ordered.columns:
        cols[RUN_ID] = ordered["run_id"]
    for key, (_, label) in CONFIG_COLUMNS.items():
        if key in ordered.columns and ordered[key].notna().any():
            cols[label] = ordered[key]
    metric_cols = [f"{s}_{m}" for m in METRIC_LABELS for s in ("mean", "max")]
    metric_cols += [o for o in (*objectives, *maximize) if o not in metric_cols]
    for col in metric_cols:
        if col in ordered.columns:
            cols[column_label(col)] = ordered[col]
    return pd.DataFrame(cols).reset_index(drop=True)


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
                ax.set_xlabel(column_label(xj), fontsize=8)
            if j == 0:
                ax.set_ylabel(column_label(yi), fontsize=8)
    axes[0][min(1, k - 1)].legend(fontsize=7)
    fig.suptitle(f"Pareto front: {len(front)} of {len(df)} runs")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


__all__ = [
    "ALIASES",
    "CONFIG_COLUMNS",
    "DEFAULT_OBJECTIVES",
    "METRIC_LABELS",
    "RUN_ID",
    "TABLE_TITLE",
    "column_label",
    "config_label",
    "counted_runs",
    "counted_trials",
    "front_table",
    "objective_name",
    "pareto_front",
    "parse_objectives",
    "plot_front",
    "runs_frame",
    "uncounted_trials",
    "write_table",
]
