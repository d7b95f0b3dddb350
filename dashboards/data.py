"""What the report shows, read from the stores and shaped into frames (nothing is drawn).

:func:`read_report_data` reads everything a report needs, MLflow runs, metric histories,
artifacts and the Optuna study, before anything is written, so that a missing experiment,
store or study leaves the report folder alone.

Only runs that count enter it (see :func:`studies.pareto.counted_runs`): seed runs of
COMPLETE trials and finished grid cells. A configuration is a trial of a study, or a
(pretraining run, initialisation) pair of an EQLM grid. Held-out validations (``lander
validate``) are read from their summary runs for a section of their own; their runs are
never counted as a trial's.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from dashboards.study import importances, load_study, plottable
from lander.vocabulary import (
    EPISODE_COUNT,
    EPISODE_RETURN,
    GLIDESLOPE_RATE,
    HACKING_COUNTS,
    LOSS,
    RUN_CELL,
    SUCCESS_RATE,
    TAG_INIT,
    TAG_KIND,
    TAG_PRETRAIN,
    TAG_SCHEDULER,
    TAG_SEED,
    TAG_TRIAL,
    TERMINAL_METRICS,
    TEST_FILE,
    TEST_PREFIX,
    TRAJECTORY_FILE,
)
from studies.pareto import (
    DEFAULT_OBJECTIVES,
    config_label,
    counted_runs,
    counted_trials,
    front_table,
    pareto_front,
    runs_frame,
    uncounted_trials,
)
from studies.stores import experiment_id, open_tracking, quiet_artifact_downloads
from studies.validation import ValidationTable, read_validations

CURVE_CONFIGS = 6
"""Configurations drawn as learning curves (the best ones; more would be unreadable)."""
TEST_CONFIGS = 8
"""Configurations whose test episodes are read for the box plots and test tables."""


@dataclass
class Config:
    """One configuration: a trial, or a grid's (pretrain, init) pair, and its runs."""

    key: Any
    label: str
    runs: list[Any]
    parent_run: str | None = None


@dataclass
class Curve:
    """A configuration's learning curve: the moving average over seeds, mean and std."""

    label: str
    seeds: int
    episode: np.ndarray
    mean: np.ndarray
    std: np.ndarray


@dataclass
class Pareto:
    """The front over ``objectives`` of the counted runs (``frame``), and its table."""

    frame: pd.DataFrame
    front: pd.DataFrame
    objectives: list[str]
    table: pd.DataFrame


@dataclass
class ReportData:
    """Everything the figures and the page are made of."""

    experiment: str
    tracking_uri: str
    experiment_id: str
    grid: bool
    seeds: list[Any]
    configs: list[Config]
    curves: list[Curve]
    window: int
    """The moving-average window of the last curve (shorter for short studies)."""
    study: Any | None
    """The Optuna study when it has two complete trials with parameters, else None."""
    importances: dict[str, float]
    tests: dict[str, pd.DataFrame]
    """Test episodes (all seeds) by configuration label, best configuration first."""
    trajectory: pd.DataFrame | None
    pareto: Pareto | None
    means: pd.DataFrame
    """Per configuration label: the mean over its seeds of each :func:`summary_columns`."""
    validations: list[ValidationTable] = field(default_factory=list)
    """The study's held-out validations (``lander validate``), oldest first."""
    population: bool = False
    """The trials are the members of a population (PBT) study."""

    @property
    def noun(self) -> str:
        """What one configuration is called: a trial, a member or a (pretrain, init) pair."""
        return "(pretrain, init) pair" if self.grid else "member" if self.population else "trial"


def is_population(trials: list[Any]) -> bool:
    """Whether the trial runs are a population's members (they name their scheduler)."""
    return any(TAG_SCHEDULER in r.data.tags for r in trials)


def group_configs(seeds: list[Any], trials: list[Any], grid: bool) -> list[Config]:
    """Configurations, best first (studies by trial loss, grids by mean xy-position)."""
    groups: dict[Any, list[Any]] = {}
    for run in seeds:
        t = run.data.tags
        key = (int(t[TAG_PRETRAIN]), int(t[TAG_INIT])) if grid else t[TAG_TRIAL]
        groups.setdefault(key, []).append(run)
    parents = {r.data.tags.get(TAG_TRIAL): r for r in trials}
    noun = "member" if is_population(trials) else "trial"
    ranked_by = f"{TEST_PREFIX}{DEFAULT_OBJECTIVES[0]}"  # the mean xy-position

    def score(key: Any) -> tuple[bool, float]:
        if grid:
            values = [r.data.metrics.get(ranked_by) for r in groups[key]]
        else:
            parent = parents.get(key)
            values = [None if parent is None else parent.data.metrics.get(LOSS)]
        found = [v for v in values if v is not None]
        return (not found, float(np.mean(found)) if found else 0.0)

    out = []
    for key in sorted(groups, key=lambda k: (*score(k), str(k))):
        runs = sorted(groups[key], key=lambda r: int(r.data.tags.get(TAG_SEED, 0)))
        if grid:
            out.append(Config(key, config_label({"pretrain": key[0], "init": key[1]}), runs))
        else:
            parent = parents.get(key)
            parent_run = None if parent is None else parent.info.run_id
            out.append(Config(key, config_label({noun: key}), runs, parent_run))
    return out


def read_artifact(client: Any, run_id: str, name: str) -> pd.DataFrame | None:
    """A run's parquet artifact ``name`` (None when the run has none)."""
    if name not in {a.path for a in client.list_artifacts(run_id)}:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        return pd.read_parquet(client.download_artifacts(run_id, name, tmp))


def moving_average(y: np.ndarray, window: int) -> np.ndarray:
    """The mean of each full ``window`` of ``y`` (the window is cut to ``len(y)``)."""
    w = max(1, min(window, len(y)))
    return np.convolve(y, np.ones(w) / w, mode="valid")


def learning_curves(client: Any, configs: list[Config], window: int) -> tuple[list[Curve], int]:
    """The return history of each configuration's seeds, smoothed, as mean and std.

    Returns:
        The curves (configurations with under two episodes in a seed are left out) and
        the window used last: short studies get ``episodes // 10`` to keep most of it.
    """
    curves, used_window = [], window
    for config in configs:
        histories = []
        for run in config.runs:
            hist = client.get_metric_history(run.info.run_id, EPISODE_RETURN)
            histories.append(np.array([m.value for m in sorted(hist, key=lambda m: m.step)]))
        n = min((len(h) for h in histories), default=0)
        if n < 2:
            continue
        w = min(window, max(1, n // 10))
        used_window = w
        stack = np.stack([moving_average(h[:n], w) for h in histories])
        episode = np.arange(stack.shape[1]) + w
        curves.append(
            Curve(config.label, len(histories), episode, stack.mean(axis=0), stack.std(axis=0))
        )
    return curves, used_window


def summary_columns(frame: pd.DataFrame) -> list[str]:
    """The test statistics of a test table that ``frame`` (a runs frame) holds."""
    cols = [f"{s}_{k}" for k in TERMINAL_METRICS for s in ("mean", "max")]
    cols += [SUCCESS_RATE, GLIDESLOPE_RATE]
    return [c for c in cols if c in frame.columns]


def config_means(configs: list[Config]) -> pd.DataFrame:
    """Per configuration label, the mean over its seed runs of each summary column."""
    frame = runs_frame([r for c in configs for r in c.runs])
    cols = summary_columns(frame)
    if not cols:
        return pd.DataFrame()
    of_run = {r.info.run_id: c.label for c in configs for r in c.runs}
    frame["config"] = [of_run[r] for r in frame["run_id"]]
    return frame.groupby("config", sort=False)[cols].mean()


def read_pareto(seeds: list[Any]) -> Pareto | None:
    """The front over :data:`studies.pareto.DEFAULT_OBJECTIVES` (None: fewer than two runs
    or objectives not recorded)."""
    frame = runs_frame(seeds)
    objectives = list(DEFAULT_OBJECTIVES)
    if not set(objectives) <= set(frame.columns) or len(frame) < 2:
        return None
    front = pareto_front(frame, objectives)
    return Pareto(frame, front, objectives, front_table(front, objectives))


def hacking_line(episodes: pd.DataFrame | None, runs: list[Any]) -> str:
    """The reward-hacking line of a test table: from the test episodes when stored, else
    from ``test_landed`` / ``test_truncated`` / ``test_hard_landings`` metrics, else a
    line saying that these runs did not record it."""
    from lander.stats import terminal_table_markdown

    if episodes is not None and len(episodes):
        return terminal_table_markdown(episodes).splitlines()[-1]
    names = (*HACKING_COUNTS, EPISODE_COUNT)
    if runs and all(all(f"{TEST_PREFIX}{k}" in r.data.metrics for k in names) for r in runs):
        c = {k: int(sum(r.data.metrics[f"{TEST_PREFIX}{k}"] for r in runs)) for k in names}
        landed, truncated, hard = (c[k] for k in HACKING_COUNTS)
        return (
            f"reward hacking: {landed} of {c[EPISODE_COUNT]} reached r_z <= 0, "
            f"{truncated} truncated (hovering), {hard} landed at >= 2 m/s"
        )
    return (
        "reward hacking: not recorded for these runs (they keep no per-episode test data); "
        "counts of r_z <= 0, hovering and hard landings are unknown"
    )


def _nothing_to_report(client: Any, eid: str, experiment: str) -> str:
    """Why an experiment without counted runs has no report, and what to do about it."""
    unfinished = [r for r in uncounted_trials(client, eid) if r.info.status != "FAILED"]
    if not unfinished:
        return (
            f"--experiment {experiment!r} has no seed runs of complete trials "
            "or finished grid cells to report"
        )
    noun = "members" if is_population(unfinished) else "trials"
    return (
        f"--experiment {experiment!r} has no finished {noun} yet ({len(unfinished)} "
        f"unfinished); rerun its sweep to finish them, then report"
    )


def read_report_data(
    experiment: str, tracking_uri: str, storage: str | None = None, smooth_episodes: int = 150
) -> ReportData:
    """Read and shape everything the report of ``experiment`` shows.

    Args:
        storage: the Optuna storage (``--storage``); by default the trial runs' masked
            ``lander.optuna_storage`` tag, completed with this URL's password if masked.
        smooth_episodes: the moving-average window of the learning curves.

    Raises:
        ValueError: the experiment does not exist or holds no runs that count.
        StudyError: a store cannot be opened (one line).
    """
    quiet_artifact_downloads()
    client = open_tracking(tracking_uri, create=False)
    eid = experiment_id(client, experiment, tracking_uri)
    seeds = counted_runs(client, eid)
    if not seeds:
        raise ValueError(_nothing_to_report(client, eid, experiment))
    grid = any(r.data.tags.get(TAG_KIND) == RUN_CELL for r in seeds)
    trials = [] if grid else counted_trials(client, eid)
    study = None if grid else load_study(trials, storage, experiment)
    if study is not None and not plottable(study):
        study = None
    configs = group_configs(seeds, trials, grid)
    curves, window = learning_curves(client, configs[:CURVE_CONFIGS], smooth_episodes)
    tests: dict[str, pd.DataFrame] = {}
    for config in configs[:TEST_CONFIGS]:
        frames = [
            f
            for r in config.runs
            if (f := read_artifact(client, r.info.run_id, TEST_FILE)) is not None
        ]
        if frames:
            tests[config.label] = pd.concat(frames, ignore_index=True)
    trajectory = None
    if tests:
        best = next(c for c in configs if c.label in tests)
        trajectory = read_artifact(client, best.runs[0].info.run_id, TRAJECTORY_FILE)
    return ReportData(
        experiment=experiment,
        tracking_uri=tracking_uri,
        experiment_id=eid,
        grid=grid,
        seeds=seeds,
        configs=configs,
        curves=curves,
        window=window,
        study=study,
        importances={} if study is None else importances(study),
        tests=tests,
        trajectory=trajectory,
        pareto=read_pareto(seeds),
        means=config_means(configs),
        validations=read_validations(client, eid),
        population=is_population(trials),
    )


__all__ = [
    "Config",
    "Curve",
    "Pareto",
    "ReportData",
    "config_means",
    "group_configs",
    "hacking_line",
    "is_population",
    "learning_curves",
    "moving_average",
    "read_artifact",
    "read_pareto",
    "read_report_data",
    "summary_columns",
]
