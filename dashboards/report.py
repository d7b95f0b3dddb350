"""A static HTML report of one experiment, from stored results only (MLflow, Optuna).

``build_report`` writes ``DIR/index.html`` with PNG figures beside it and no external
resources, one section per kind of result the experiment holds: learning curves, the TPE
study's parallel coordinates and parameter importances, terminal states with KDE
marginals, box plots per configuration, an example trajectory, the Pareto front and its
table, and the test tables, each linked to its MLflow runs.

Only runs that count enter it (see :func:`studies.pareto.counted_runs`): seed runs of
COMPLETE trials and finished grid cells. A configuration is a trial of a study, or a
(pretraining run, initialisation) pair of an EQLM grid.
"""

from __future__ import annotations

import html
import os
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from studies.errors import StudyError
from studies.pareto import (
    DEFAULT_OBJECTIVES,
    RUN_ID,
    TABLE_TITLE,
    column_label,
    counted_runs,
    counted_trials,
    front_table,
    pareto_front,
    runs_frame,
)
from studies.stores import (
    experiment_id,
    mask_url,
    open_storage,
    open_tracking,
    with_credentials,
)

TEST_KEYS = ("xy_position_m", "xy_velocity_mps", "z_velocity_mps", "fuel_kg")
WORKFLOW_QUERY = "workflowType=machine_learning"
"""MLflow 3 opens links in its GenAI view (no runs shown) unless the query asks for this."""
PARALLEL_CMAP = ("viridis", 0.0, 0.8)
"""Parallel coordinates: viridis cut before its pale yellow end, so that every line shows
on the white background (Optuna's own map, Blues, draws the worst trials white)."""
HACKING_COUNTS = ("landed", "truncated", "hard_landings")
"""Reward-hacking counts a run may record as ``test_<count>`` metrics (with ``test_episodes``)."""


def experiment_url(ui_url: str, experiment_id: str) -> str:
    return f"{ui_url}/#/experiments/{experiment_id}?{WORKFLOW_QUERY}"


def run_url(ui_url: str, experiment_id: str, run_id: str) -> str:
    return f"{ui_url}/#/experiments/{experiment_id}/runs/{run_id}?{WORKFLOW_QUERY}"


def _link(url: str, text: str) -> str:
    return f'<a href="{html.escape(url)}">{html.escape(text)}</a>'


@dataclass
class Report:
    out: Path
    sections: list[str] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)

    def figure(self, fig: Any, name: str, title: str, caption: str) -> None:
        fig.savefig(self.out / name, dpi=100)
        plt.close(fig)
        self.figures.append(name)
        self.sections.append(
            f'<section id="{name[:-4]}"><h2>{html.escape(title)}</h2>'
            f'<img src="{name}" alt="{html.escape(title)}">'
            f"<p>{html.escape(caption)}</p></section>"
        )

    def section(self, anchor: str, title: str, parts: list[str]) -> None:
        self.sections.append(
            f'<section id="{anchor}"><h2>{html.escape(title)}</h2>{"".join(parts)}</section>'
        )


def table_html(frame: pd.DataFrame, index: bool = False) -> str:
    """A table whose cells may hold links (the caller escapes text cells)."""
    return frame.to_html(index=index, escape=False, float_format=lambda x: f"{x:.3f}")


def _artifact(client: Any, run_id: str, name: str) -> pd.DataFrame | None:
    names = {a.path for a in client.list_artifacts(run_id)}
    if name not in names:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = client.download_artifacts(run_id, name, tmp)
        return pd.read_parquet(path)


# ------------------------------------------------------------------ the study


def study_storage(tag: str | None, storage: str | None) -> str | None:
    """The Optuna storage to read: a masked tag gets the user's credentials
    (:func:`studies.stores.with_credentials`), else ``storage`` (``--storage``) wins over
    the tag. A password in a tag is never used: the tag is masked first."""
    if tag is not None:
        masked = mask_url(tag)
        if "***" in masked:
            return str(with_credentials(masked, storage))
        return storage or masked
    return storage


def load_study(trials: list[Any], storage: str | None, experiment: str) -> Any:
    """The Optuna study of the trial runs (None when there is none to read).

    The study is the runs' ``lander.study`` tag (else the experiment's name), in the
    storage of :func:`study_storage`.

    Raises:
        StudyError: the storage is missing, cannot be opened, or lacks the study (one line).
    """
    tags = {r.data.tags.get("lander.optuna_storage") for r in trials} - {None}
    names = {r.data.tags.get("lander.study") for r in trials} - {None} or {experiment}
    if len(names) != 1 or (not tags and storage is None):
        return None
    url = study_storage(sorted(tags)[0] if tags else None, storage)
    if url is None:
        return None
    import optuna

    name = names.pop()
    try:
        opened = open_storage(url, create=False)
    except StudyError as exc:
        raise StudyError(f"{exc} (give the study's storage with --storage)") from None
    if name not in {s.study_name for s in optuna.get_all_study_summaries(opened)}:
        raise StudyError(
            f"study {name!r} is not in {mask_url(url)} (give its storage with --storage)"
        )
    return optuna.load_study(study_name=name, storage=opened)


# ---------------------------------------------------------------- the report


@dataclass
class Config:
    """One configuration: a trial, or a grid's (pretrain, init) pair, and its runs."""

    key: Any
    label: str
    runs: list[Any]
    parent_run: str | None = None


def _configs(seeds: list[Any], trials: list[Any], grid: bool) -> list[Config]:
    """Configurations, best first (studies by trial loss, grids by mean xy-position)."""
    groups: dict[Any, list[Any]] = {}
    for run in seeds:
        t = run.data.tags
        key = (int(t["lander.pretrain"]), int(t["lander.init"])) if grid else t["lander.trial"]
        groups.setdefault(key, []).append(run)
    parents = {r.data.tags.get("lander.trial"): r for r in trials}

    def score(key: Any) -> tuple[bool, float]:
        if grid:
            values = [r.data.metrics.get("test_mean_xy_position_m") for r in groups[key]]
        else:
            parent = parents.get(key)
            values = [None if parent is None else parent.data.metrics.get("loss")]
        found = [v for v in values if v is not None]
        return (not found, float(np.mean(found)) if found else 0.0)

    out = []
    for key in sorted(groups, key=lambda k: (*score(k), str(k))):
        runs = sorted(groups[key], key=lambda r: int(r.data.tags.get("lander.seed", 0)))
        if grid:
            out.append(Config(key, f"pretrain {key[0]}, init {key[1]}", runs))
        else:
            parent = parents.get(key)
            out.append(
                Config(key, f"trial {key}", runs, None if parent is None else parent.info.run_id)
            )
    return out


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
        storage: the Optuna storage (``--storage``); by default the trial runs' masked
            ``lander.optuna_storage`` tag, completed with this URL's password if masked.

    Raises:
        ValueError: the experiment does not exist or holds no runs that count.
        StudyError: a store cannot be opened (one line).
    """
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
    client = open_tracking(tracking_uri, create=False)
    eid = experiment_id(client, experiment, tracking_uri)
    seeds = counted_runs(client, eid)
    if not seeds:
        raise ValueError(
            f"--experiment {experiment!r} has no seed runs of complete trials "
            "or finished grid cells to report"
        )
    grid = any(r.data.tags.get("lander.kind") == "cell" for r in seeds)
    trials = [] if grid else counted_trials(client, eid)
    study = None if grid else load_study(trials, storage, experiment)
    configs = _configs(seeds, trials, grid)
    out.mkdir(parents=True, exist_ok=True)
    report = Report(out)
    _learning_curves(report, client, configs[:6], smooth_episodes)
    if study is not None:
        _study_plots(report, study)
    tests: dict[str, pd.DataFrame] = {}
    for config in configs[:8]:
        frames = [
            f
            for r in config.runs
            if (f := _artifact(client, r.info.run_id, "test_episodes.parquet")) is not None
        ]
        if frames:
            tests[config.label] = pd.concat(frames, ignore_index=True)
    if tests:
        best = next(iter(tests))
        report.figure(
            terminal_figure(tests[best], best),
            "terminal_states.png",
            "Terminal states (Figure 4.11)",
            f"{len(tests[best])} test episodes of the best configuration ({best}), all seeds.",
        )
        _box_plots(report, tests)
        best_config = next(c for c in configs if c.label == best)
        example = _artifact(client, best_config.runs[0].info.run_id, "example_trajectory.parquet")
        if example is not None:
            _trajectory(report, example)
    _pareto(report, seeds, eid, ui_url)
    _test_tables(report, configs, tests, grid, eid, ui_url)
    index = out / "index.html"
    index.write_text(_page(experiment, tracking_uri, eid, ui_url, seeds, configs, grid, report))
    return index


def _page(
    experiment: str,
    uri: str,
    eid: str,
    ui_url: str,
    seeds: list[Any],
    configs: list[Config],
    grid: bool,
    report: Report,
) -> str:
    if grid:
        tags = [r.data.tags for r in seeds]
        p, i, s = ({t[f"lander.{k}"] for t in tags} for k in ("pretrain", "init", "seed"))
        what = (
            f"EQLM grid: {len(seeds)} finished cells (pretraining run, initialisation, seed) "
            f"over {len(p)} pretraining runs x {len(i)} initialisations x {len(s)} seeds; "
            f"{len(configs)} (pretrain, init) pairs"
        )
    else:
        what = f"Study: {len(configs)} complete trials, {len(seeds)} seed runs"
    return (
        "<!DOCTYPE html><html><head><meta charset='utf-8'>"
        f"<title>Report: {html.escape(experiment)}</title><style>"
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
        "img{max-width:100%;border:1px solid #ddd}table{border-collapse:collapse;"
        "font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}"
        "p.hacking{font-weight:bold}"
        "</style></head><body>"
        f"<h1>Experiment {html.escape(experiment)}</h1>"
        f'<p id="summary">{html.escape(what)}; tracking store {html.escape(mask_url(uri))}; '
        f"{_link(experiment_url(ui_url, eid), 'MLflow UI')}</p>"
        + "\n".join(report.sections)
        + "</body></html>"
    )


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    w = max(1, min(window, len(y)))
    return np.convolve(y, np.ones(w) / w, mode="valid")


def _learning_curves(report: Report, client: Any, configs: list[Config], window: int) -> None:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    drawn, used_window = 0, window
    for config in configs:
        curves = []
        for run in config.runs:
            hist = client.get_metric_history(run.info.run_id, "episode_return")
            curves.append(np.array([m.value for m in sorted(hist, key=lambda m: m.step)]))
        n = min((len(c) for c in curves), default=0)
        if n < 2:
            continue
        w = min(window, max(1, n // 10))  # short studies: keep most of the curve
        used_window = w
        stack = np.stack([_smooth(c[:n], w) for c in curves])
        x = np.arange(stack.shape[1]) + w
        mean, std = stack.mean(axis=0), stack.std(axis=0)
        ax.plot(x, mean, label=f"{config.label} ({len(curves)} seeds)")
        ax.fill_between(x, mean - std, mean + std, alpha=0.2)
        drawn += 1
    if not drawn:
        plt.close(fig)
        return
    ax.set_xlabel("episode (end of the moving-average window)")
    ax.set_ylabel("episode return")
    ax.set_title(f"Learning curves: mean +/- std over seeds, {used_window}-episode moving average")
    ax.legend(fontsize=8)
    fig.tight_layout()
    report.figure(
        fig,
        "learning_curves.png",
        "Learning curves (Figure 4.7)",
        "Best trials by loss; the band is one standard deviation across seeds.",
    )


def parallel_figure(study: Any) -> Any:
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


def _study_plots(report: Report, study: Any) -> None:
    import optuna

    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if len(complete) < 2 or not complete[0].params:
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        report.figure(
            parallel_figure(study),
            "parallel_coordinates.png",
            "Parallel coordinates (Figures 4.3/4.4)",
            "Each line is a trial; the colour is its loss (dark: low).",
        )
        try:
            importances = optuna.importance.get_param_importances(study)
        except Exception:  # fANOVA needs spread in the values
            importances = {}
    if importances:
        fig, ax = plt.subplots(figsize=(7, 1.6 + 0.4 * len(importances)))
        names = list(importances)[::-1]
        ax.barh(names, [importances[n] for n in names])
        ax.set_xlabel("importance (fANOVA)")
        ax.set_title("Parameter importances for the loss")
        fig.tight_layout()
        report.figure(
            fig,
            "importances.png",
            "Parameter importances",
            "Optuna's fANOVA importance of each searched parameter.",
        )


def terminal_figure(frame: pd.DataFrame, label: str) -> Any:
    """Terminal xy-position against z-velocity with KDE marginals (Figure 4.11).

    The marginals share the main axes' scales and show no tick labels of their own, so
    that no labels overlap.
    """
    from matplotlib.ticker import MaxNLocator
    from scipy.stats import gaussian_kde

    x, y = frame["xy_position_m"].to_numpy(), frame["z_velocity_mps"].to_numpy()
    fig = plt.figure(figsize=(7, 7))
    grid = fig.add_gridspec(4, 4, hspace=0.08, wspace=0.08)
    main = fig.add_subplot(grid[1:, :3])
    top = fig.add_subplot(grid[0, :3], sharex=main)
    side = fig.add_subplot(grid[1:, 3], sharey=main)
    main.scatter(x, y, s=6, alpha=0.5)
    main.set_xlabel("terminal xy-position (m)")
    main.set_ylabel("terminal z-velocity (m/s)")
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


def _box_plots(report: Report, tests: dict[str, pd.DataFrame]) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    labels = list(tests)
    for ax, key in zip(axes, ("fuel_kg", "xy_position_m"), strict=True):
        ax.boxplot([f[key].to_numpy() for f in tests.values()])
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(column_label(key))
    fig.suptitle("Test episodes per configuration")
    fig.tight_layout()
    report.figure(
        fig,
        "box_plots.png",
        "Box plots per configuration (Figure 5.8)",
        "Fuel and terminal xy-position over the test episodes of each configuration.",
    )


def _trajectory(report: Report, traj: pd.DataFrame) -> None:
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
    report.figure(
        fig,
        "trajectory.png",
        "Example trajectory (Figures 4.12/4.13)",
        "Position, velocity and commanded thrust of one greedy test episode.",
    )


def _pareto(report: Report, seeds: list[Any], eid: str, ui_url: str) -> None:
    frame = runs_frame(seeds)
    objectives = list(DEFAULT_OBJECTIVES)
    if not set(objectives) <= set(frame.columns) or len(frame) < 2:
        return
    front = pareto_front(frame, objectives)
    x, y = "mean_xy_position_m", "mean_z_velocity_mps"
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.scatter(frame[x], frame[y], s=12, color="0.6", label="runs")
    ax.scatter(front[x], front[y], s=20, color="tab:red", label="Pareto front")
    ax.set_xlabel(column_label(x))
    ax.set_ylabel(column_label(y))
    ax.set_title("Pareto front, shown over two of its objectives")
    ax.legend()
    fig.tight_layout()
    labels = ", ".join(column_label(o) for o in objectives)
    report.figure(
        fig,
        "pareto.png",
        "Pareto front",
        f"{len(front)} of {len(frame)} runs are non-dominated over {labels} (all minimised).",
    )
    table = front_table(front, objectives)
    # Each row links to its own run: the id is the row's, after the table's sorting.
    table[RUN_ID] = [_link(run_url(ui_url, eid, r), r[:8]) for r in table[RUN_ID]]
    report.section(
        "pareto_table",
        TABLE_TITLE,
        [
            table_html(table),
            f"<p>The same table as `lander pareto --experiment ...`: {len(front)} runs, "
            f"sorted by {html.escape(column_label(objectives[0]))}.</p>",
        ],
    )


def _summary_columns(frame: pd.DataFrame) -> list[str]:
    cols = [f"{s}_{k}" for k in TEST_KEYS for s in ("mean", "max")]
    cols += ["success_rate", "glideslope_rate"]
    return [c for c in cols if c in frame.columns]


def hacking_line(episodes: pd.DataFrame | None, runs: list[Any]) -> str:
    """The reward-hacking line of a test table: from the test episodes when stored, else
    from ``test_landed`` / ``test_truncated`` / ``test_hard_landings`` metrics, else a
    line saying that these runs did not record it."""
    from lander.stats import terminal_table_markdown

    if episodes is not None and len(episodes):
        return terminal_table_markdown(episodes).splitlines()[-1]
    keys = [f"test_{k}" for k in (*HACKING_COUNTS, "episodes")]
    if runs and all(all(k in r.data.metrics for k in keys) for r in runs):
        c = {
            k: int(sum(r.data.metrics[f"test_{k}"] for r in runs))
            for k in (*HACKING_COUNTS, "episodes")
        }
        return (
            f"reward hacking: {c['landed']} of {c['episodes']} reached r_z <= 0, "
            f"{c['truncated']} truncated (hovering), {c['hard_landings']} landed at >= 2 m/s"
        )
    return (
        "reward hacking: not recorded for these runs (they keep no per-episode test data); "
        "counts of r_z <= 0, hovering and hard landings are unknown"
    )


def _hacking_p(line: str) -> str:
    return f'<p class="hacking">{html.escape(line)}</p>'


def _test_tables(
    report: Report,
    configs: list[Config],
    tests: dict[str, pd.DataFrame],
    grid: bool,
    eid: str,
    ui_url: str,
) -> None:
    from lander.stats import terminal_table, terminal_table_markdown

    frame = runs_frame([r for c in configs for r in c.runs])
    cols = _summary_columns(frame)
    if not cols:
        return
    of_run = {r.info.run_id: c for c in configs for r in c.runs}
    frame["config"] = [of_run[r].label for r in frame["run_id"]]
    means = frame.groupby("config", sort=False)[cols].mean()
    rows = []
    for config in configs:
        if grid:
            head: dict[str, Any] = {"Pre. Run": config.key[0], "Init. Run": config.key[1]}
        else:
            text = config.label
            head = {
                "Trial": _link(run_url(ui_url, eid, config.parent_run), text)
                if config.parent_run
                else html.escape(text)
            }
        head["Seeds"] = len(config.runs)
        rows.append({**head, **{column_label(c): means.loc[config.label, c] for c in cols}})
    summary = pd.DataFrame(rows)
    all_runs = [r for c in configs for r in c.runs]
    every = pd.concat(list(tests.values()), ignore_index=True) if tests else None
    summary_line = hacking_line(every, all_runs)
    if tests and len(tests) < len(configs):
        summary_line += f" (test episodes of the {len(tests)} configurations tabulated below)"
    what = "(pretrain, init) pair" if grid else "trial"
    parts = [
        f"<h3>All configurations</h3><p>Mean over each {what}'s seeds of the per-seed test "
        "statistics (Table 4.4 statistics per run).</p>",
        table_html(summary),
        _hacking_p(summary_line),
    ]
    for label, episodes in tests.items():
        config = next(c for c in configs if c.label == label)
        table = terminal_table(episodes)
        lines = terminal_table_markdown(episodes).splitlines()[-2:]
        parts += [
            f"<h3>{html.escape(label)}: {len(episodes)} test episodes over "
            f"{len(config.runs)} seeds</h3>",
            table_html(table, index=True),
            f"<p>{html.escape(lines[0])}</p>",
            _hacking_p(lines[1]),
        ]
    report.section("test_tables", "Test tables", parts)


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
