"""A static HTML report of one experiment, from stored results only (MLflow, Optuna).

``build_report`` writes ``DIR/index.html`` with PNG figures beside it and no external
resources, one section per kind of result the experiment holds: learning curves, the TPE
study's parallel coordinates and parameter importances, terminal states with KDE
marginals, box plots per configuration, an example trajectory, the Pareto front, and the
test tables, each linked to its MLflow runs.
"""

from __future__ import annotations

import html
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
from mlflow.tracking import MlflowClient

from studies.pareto import pareto_front, table_62

TEST_KEYS = ("xy_position_m", "xy_velocity_mps", "z_velocity_mps", "fuel_kg")
LABELS = {
    "xy_position_m": "xy-position (m)",
    "xy_velocity_mps": "xy-velocity (m/s)",
    "z_velocity_mps": "z-velocity (m/s)",
    "fuel_kg": "fuel (kg)",
}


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

    def table(self, frame: pd.DataFrame, anchor: str, title: str, caption: str = "") -> None:
        body = frame.to_html(index=False, escape=False, float_format=lambda x: f"{x:.3f}")
        self.sections.append(
            f'<section id="{anchor}"><h2>{html.escape(title)}</h2>{body}'
            f"<p>{html.escape(caption)}</p></section>"
        )


def _runs(client: MlflowClient, experiment_id: str, kind: str) -> list[Any]:
    return list(
        client.search_runs([experiment_id], f"tags.`lander.kind` = '{kind}'", max_results=50_000)
    )


def _artifact(client: MlflowClient, run_id: str, name: str) -> pd.DataFrame | None:
    names = {a.path for a in client.list_artifacts(run_id)}
    if name not in names:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = client.download_artifacts(run_id, name, tmp)
        return pd.read_parquet(path)


def _link(ui_url: str, experiment_id: str, run_id: str, text: str) -> str:
    return f'<a href="{ui_url}/#/experiments/{experiment_id}/runs/{run_id}">{html.escape(text)}</a>'


def build_report(
    experiment: str,
    tracking_uri: str,
    out: Path,
    ui_url: str = "http://127.0.0.1:5000",
    smooth_episodes: int = 150,
) -> Path:
    """Write the report; returns the path of ``index.html``.

    Raises:
        ValueError: if the experiment does not exist or holds no runs.
    """
    client = MlflowClient(tracking_uri)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        names = sorted(e.name for e in client.search_experiments())
        raise ValueError(f"no experiment {experiment!r} in {tracking_uri}; available: {names}")
    eid = str(exp.experiment_id)
    trials = _runs(client, eid, "trial")
    seeds = _runs(client, eid, "seed") + _runs(client, eid, "cell")  # studies, EQLM grids
    if not seeds:
        raise ValueError(f"experiment {experiment!r} has no seed or cell runs to report")
    out.mkdir(parents=True, exist_ok=True)
    report = Report(out)
    by_trial: dict[str, list[Any]] = {}
    for run in seeds:
        tags = run.data.tags
        # A grid cell's configuration is its (pretrain, init) pair.
        key = tags.get("lander.trial") or f"{tags.get('lander.pretrain')}/{tags.get('lander.init')}"
        by_trial.setdefault(key, []).append(run)
    loss = {r.data.tags.get("lander.trial"): r.data.metrics.get("loss") for r in trials}
    ranked = sorted(by_trial, key=lambda t: (loss.get(t) is None, loss.get(t) or 0.0))
    _learning_curves(report, client, by_trial, ranked[:6], smooth_episodes)
    _study_plots(report, trials)
    tests = {
        t: [
            f
            for r in by_trial[t]
            if (f := _artifact(client, r.info.run_id, "test_episodes.parquet")) is not None
        ]
        for t in ranked[:8]
    }
    tests = {t: f for t, f in tests.items() if f}
    if tests:
        _terminal_scatter(report, pd.concat(tests[next(iter(tests))]), next(iter(tests)))
        _box_plots(report, tests)
        example = _artifact(
            client, by_trial[next(iter(tests))][0].info.run_id, "example_trajectory.parquet"
        )
        if example is not None:
            _trajectory(report, example)
    _pareto(report, seeds, eid, ui_url)
    _test_tables(report, seeds, trials, eid, ui_url)
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'>"
        f"<title>Report: {html.escape(experiment)}</title><style>"
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
        "img{max-width:100%;border:1px solid #ddd}table{border-collapse:collapse;"
        "font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}"
        "</style></head><body>"
        f"<h1>Experiment {html.escape(experiment)}</h1>"
        f"<p>{len(trials)} trials, {len(seeds)} seed runs; tracking store "
        f"{html.escape(tracking_uri)}; <a href='{ui_url}/#/experiments/{eid}'>MLflow UI</a>"
        "</p>" + "\n".join(report.sections) + "</body></html>"
    )
    index = out / "index.html"
    index.write_text(page)
    return index


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    w = max(1, min(window, len(y)))
    return np.convolve(y, np.ones(w) / w, mode="valid")


def _learning_curves(
    report: Report,
    client: MlflowClient,
    by_trial: dict[str, list[Any]],
    trials: list[str],
    window: int,
) -> None:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    drawn, used_window = 0, window
    for trial in trials:
        curves = []
        for run in by_trial[trial]:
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
        ax.plot(x, mean, label=f"trial {trial} ({len(curves)} seeds)")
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


def _study_plots(report: Report, trials: list[Any]) -> None:
    storages = {r.data.tags.get("lander.optuna_storage") for r in trials} - {None}
    study_names = {r.data.tags.get("lander.study") for r in trials} - {None}
    if len(storages) != 1 or len(study_names) != 1:
        return
    import optuna
    from optuna.visualization import matplotlib as omp

    try:
        study = optuna.load_study(study_name=study_names.pop(), storage=storages.pop())
    except Exception:  # the study may live on a server this machine cannot reach
        return
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if len(complete) < 2 or not complete[0].params:
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ax = omp.plot_parallel_coordinate(study)
        fig = ax.get_figure()
        fig.set_size_inches(11, 5)  # type: ignore[union-attr]
        fig.tight_layout()  # type: ignore[union-attr]
        report.figure(
            fig,
            "parallel_coordinates.png",
            "Parallel coordinates (Figures 4.3/4.4)",
            "Each line is a trial; the colour is its loss.",
        )
        try:
            importances = optuna.importance.get_param_importances(study)
        except Exception:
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


def _terminal_scatter(report: Report, frame: pd.DataFrame, trial: str) -> None:
    from scipy.stats import gaussian_kde

    x, y = frame["xy_position_m"].to_numpy(), frame["z_velocity_mps"].to_numpy()
    fig = plt.figure(figsize=(7, 7))
    grid = fig.add_gridspec(4, 4)
    main = fig.add_subplot(grid[1:, :3])
    top = fig.add_subplot(grid[0, :3], sharex=main)
    side = fig.add_subplot(grid[1:, 3], sharey=main)
    main.scatter(x, y, s=6, alpha=0.5)
    main.set_xlabel("terminal xy-position (m)")
    main.set_ylabel("terminal z-velocity (m/s)")
    for data, ax, vertical in ((x, top, False), (y, side, True)):
        if np.ptp(data) > 0 and len(data) > 2:
            grid_pts = np.linspace(data.min(), data.max(), 200)
            dens = gaussian_kde(data)(grid_pts)
            if vertical:
                ax.plot(dens, grid_pts)
            else:
                ax.plot(grid_pts, dens)
        ax.tick_params(labelleft=not vertical, labelbottom=vertical)
    top.set_title(f"Terminal states of trial {trial}'s test episodes (KDE marginals)")
    fig.tight_layout()
    report.figure(
        fig,
        "terminal_states.png",
        "Terminal states (Figure 4.11)",
        f"{len(frame)} test episodes of the best trial, all seeds.",
    )


def _box_plots(report: Report, tests: dict[str, list[pd.DataFrame]]) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    labels = [f"trial {t}" for t in tests]
    for ax, key in zip(axes, ("fuel_kg", "xy_position_m"), strict=True):
        ax.boxplot([pd.concat(f)[key].to_numpy() for f in tests.values()])
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, fontsize=8)
        ax.set_ylabel(LABELS[key])
    fig.suptitle("Test episodes per configuration")
    fig.tight_layout()
    report.figure(
        fig,
        "box_plots.png",
        "Box plots per configuration (Figure 5.8)",
        "Fuel and terminal xy-position over the test episodes of each trial.",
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


def _seed_frame(seeds: list[Any]) -> pd.DataFrame:
    rows = []
    for r in seeds:
        tags = r.data.tags
        # A grid cell's configuration is its (pretrain, init) pair.
        row = {
            "run_id": r.info.run_id,
            "trial": tags.get("lander.trial")
            or f"{tags.get('lander.pretrain')}/{tags.get('lander.init')}",
            "seed": tags.get("lander.seed"),
        }
        for tag in ("pretrain", "init"):
            if f"lander.{tag}" in tags:
                row[tag] = tags[f"lander.{tag}"]
        row.update(
            {k[len("test_") :]: v for k, v in r.data.metrics.items() if k.startswith("test_")}
        )
        rows.append(row)
    return pd.DataFrame(rows)


def _pareto(report: Report, seeds: list[Any], eid: str, ui_url: str) -> None:
    frame = _seed_frame(seeds)
    objectives = [f"mean_{k}" for k in ("xy_position_m", "xy_velocity_mps", "z_velocity_mps")]
    if not set(objectives) <= set(frame.columns) or len(frame) < 2:
        return
    front = pareto_front(frame, objectives)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.scatter(frame[objectives[0]], frame[objectives[2]], s=12, color="0.6", label="seed runs")
    ax.scatter(
        front[objectives[0]], front[objectives[2]], s=20, color="tab:red", label="Pareto front"
    )
    ax.set_xlabel("mean terminal xy-position (m)")
    ax.set_ylabel("mean terminal z-velocity (m/s)")
    ax.set_title("Pareto front over the mean terminal states")
    ax.legend()
    fig.tight_layout()
    report.figure(
        fig,
        "pareto.png",
        "Pareto front",
        f"{len(front)} of {len(frame)} runs "
        "are non-dominated over mean xy-position, xy-velocity and z-velocity.",
    )
    table = table_62(front, list(TEST_KEYS))
    table.insert(0, "run", [_link(ui_url, eid, r, r[:8]) for r in front["run_id"]])
    report.table(table, "pareto_table", "Pareto table (Table 6.2 form)")


def _test_tables(
    report: Report, seeds: list[Any], trials: list[Any], eid: str, ui_url: str
) -> None:
    frame = _seed_frame(seeds)
    cols = [c for c in frame.columns if c.startswith(("mean_", "max_", "success", "glideslope"))]
    if not cols:
        return
    table = frame.groupby("trial")[cols].mean().reset_index()
    parents = {r.data.tags.get("lander.trial"): r.info.run_id for r in trials}
    table.insert(
        0,
        "run",
        [
            _link(ui_url, eid, parents[t], f"trial {t}") if t in parents else str(t)
            for t in table["trial"]
        ],
    )
    table = table.drop(columns=["trial"])
    report.table(
        table,
        "test_tables",
        "Test tables",
        "Mean over each trial's seeds of the per-seed test statistics (Table 4.4).",
    )


__all__ = ["build_report"]
