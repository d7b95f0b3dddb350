"""DQN and PPO agents trained over seeds through the study engine (Tables 4.4, 4.5, 4.7,
5.4, A.3) and the searches behind Tables 4.3 and 4.6.

A table's configurations run as grid studies of the engine, in the stores of the scale:
one trial per thesis column, its seeds in batched seed tasks that checkpoint (so a killed
``lander reproduce`` resumes inside a long run, not only between trials), every seed
tested greedily on the thesis's test episodes by the worker and recorded in MLflow. The
table then reads each seed's learning curve and test episodes back from MLflow, picks the
agent the thesis's rule picks (never by its test) and shows it beside all seeds pooled.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from lander.vocabulary import (
    CURVE_FILE,
    TAG_KIND,
    TAG_PARENT,
    TAG_SEED,
    TERMINAL_METRICS,
    TEST_FILE,
    RUN_SEED,
)
from studies.reproduce.budget import Work
from studies.reproduce.catalogue import CATALOGUE
from studies.reproduce.result import Reproduction, RunContext, Runner
from studies.reproduce.selection import Rule, best_seed
from studies.reproduce.table import Measured

CHECKPOINT_EVERY_STEPS = 100_000
"""Environment steps between the checkpoints of a seed task (a few minutes of work)."""
CPUS = 2
"""The seeds of a trial are split into this many batched tasks (this machine's cores)."""
CI_SEED = 0
"""The bootstrap of the pooled row's interval uses this generator seed (reproducible)."""


@dataclass(frozen=True)
class Column:
    """One thesis column: a configuration trained over seeds and tested."""

    name: str
    """The thesis's heading (``reward-optimised``, ``k_demo = 26``)."""
    preset: str
    rule: Rule
    agent: Mapping[str, Any] = field(default_factory=dict)
    """Overrides of the preset's hyperparameters."""


@dataclass(frozen=True)
class Trained:
    """What a column's seeds left in MLflow."""

    returns: dict[int, np.ndarray]
    """Seed -> its training returns, episode by episode (diverged seeds absent)."""
    tests: dict[int, pd.DataFrame]
    """Seed -> its test episodes' terminal states."""
    diverged: tuple[int, ...] = ()


def _study_name(result_id: str, column: Column) -> str:
    slug = "".join(c if c.isalnum() else "-" for c in column.name).strip("-")
    return f"reproduce-{result_id}-{slug}"


def _spec(
    name: str,
    column: Column,
    env: Mapping[str, Any],
    seeds: int,
    episodes: int,
    test_episodes: int,
    extra: Mapping[str, Any],
) -> dict[str, Any]:
    """A one-point grid spec: the column's configuration, its seeds and tests."""
    scenario = env.get("scenario")
    overrides = {k: v for k, v in env.items() if k != "scenario"}
    observation = overrides.pop("observation", "shaped")
    spec: dict[str, Any] = {
        "name": name,
        "kind": "grid",
        "seeds": seeds,
        "episodes": episodes,
        "test_episodes": test_episodes,
        "loss": column.rule.loss,
        "loss_last_n": column.rule.last_n,
        "agent": {"preset": column.preset, "overrides": dict(column.agent)},
        "env": {"overrides": overrides, **({"scenario": scenario} if scenario else {})},
        # the one grid point names the state the agent sees, so the trial's params say it
        "grid": {"env.observation": [observation]},
        "parallel": {
            "trials_in_flight": 1,
            "seeds_per_task": math.ceil(seeds / CPUS),
            "threads_per_task": 1,
            "checkpoint_every_steps": CHECKPOINT_EVERY_STEPS,
        },
        **extra,
    }
    return spec


def train_column(
    context: RunContext,
    result_id: str,
    column: Column,
    env: Mapping[str, Any],
    work: Work,
    extra: Mapping[str, Any] | None = None,
) -> Trained:
    """Train and test ``column`` as ``work`` says (resuming what ran), read it back."""
    from studies.engine import StudyDriver, SweepOptions
    from studies.spec import parse_spec
    from studies.stores import default_storage, default_tracking_uri

    name = _study_name(result_id, column)
    spec = parse_spec(
        _spec(name, column, env, work.seeds, work.episodes, work.test_episodes, extra or {}),
        f"reproduce {result_id}",
    )
    root = context.stores
    root.mkdir(parents=True, exist_ok=True)
    options = SweepOptions(
        storage=default_storage(root),
        tracking_uri=default_tracking_uri(root),
        ray_address=context.ray_address,
        root=root,
    )
    driver = StudyDriver(spec, options)
    if not driver.trials.nothing_to_run():
        driver.run(context.progress)
    return _read_back(options.tracking_uri or "", name)


def _read_back(tracking_uri: str, name: str) -> Trained:
    """The seeds of the study's finished trial: curves and test episodes, from MLflow."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri)
    experiment = client.get_experiment_by_name(name)
    if experiment is None:
        raise RuntimeError(f"experiment {name!r} is missing after its study ran")
    eid = experiment.experiment_id
    parents = client.search_runs(
        [eid], "tags.`lander.kind` = 'trial' and attributes.status = 'FINISHED'"
    )
    if not parents:
        raise RuntimeError(f"study {name!r} has no finished trial (see its MLflow runs)")
    parent = parents[0].info.run_id
    query = f"tags.`{TAG_PARENT}` = '{parent}' and tags.`{TAG_KIND}` = '{RUN_SEED}'"
    returns: dict[int, np.ndarray] = {}
    tests: dict[int, pd.DataFrame] = {}
    diverged: list[int] = []
    with tempfile.TemporaryDirectory() as tmp:
        for run in client.search_runs([eid], query, max_results=10_000):
            seed = int(run.data.tags[TAG_SEED])
            if run.info.status != "FINISHED":
                diverged.append(seed)
                continue
            curve = pd.read_parquet(client.download_artifacts(run.info.run_id, CURVE_FILE, tmp))
            returns[seed] = curve["return"].to_numpy(dtype=np.float64)
            tests[seed] = pd.read_parquet(
                client.download_artifacts(run.info.run_id, TEST_FILE, tmp)
            )
    return Trained(dict(sorted(returns.items())), dict(sorted(tests.items())), tuple(sorted(diverged)))


def _stats(values: pd.Series) -> dict[str, float]:
    x = values.to_numpy(dtype=np.float64)
    # population std (ddof = 0), as lander.stats' terminal tables use
    return {"mean": float(x.mean()), "min": float(x.min()), "max": float(x.max()), "std": float(x.std())}


def _mean_ci(per_seed: Sequence[float]) -> tuple[float, float] | None:
    """The 95 % bootstrap interval of the mean over seeds (None for a single seed)."""
    from studies.losses import trial_loss

    if len(per_seed) < 2:
        return None
    loss = trial_loss(per_seed, np.random.default_rng(CI_SEED))
    return (loss.ci_low, loss.ci_high)


def column_rows(
    column: Column, trained: Trained, metrics: Sequence[str] = TERMINAL_METRICS
) -> list[Measured]:
    """The chosen seed's rows and the pooled rows of every metric of one column."""
    if not trained.returns:
        raise RuntimeError(f"{column.name}: every seed diverged; nothing to test")
    best = best_seed(trained.returns, column.rule)
    pooled = pd.concat(list(trained.tests.values()), ignore_index=True)
    n = len(trained.tests)
    rows = []
    for metric in metrics:
        rows.append(
            Measured(metric, _stats(trained.tests[best][metric]), f"ours: seed {best}", column.name)
        )
        per_seed = [float(t[metric].astype(float).mean()) for t in trained.tests.values()]
        rows.append(
            Measured(metric, _stats(pooled[metric]), f"ours: {n} seeds pooled", column.name, _mean_ci(per_seed))
        )
    return rows


def _columns_table(
    result_id: str,
    columns: Sequence[Column],
    env: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
    metrics: Sequence[str] = TERMINAL_METRICS,
) -> Runner:
    """A runner for a table of trained columns (one work of the catalogue per column)."""

    def run(context: RunContext) -> Reproduction:
        works = CATALOGUE[result_id].work[context.scale]  # type: ignore[index]
        measured: list[Measured] = []
        notes: list[str] = []
        for column, work in zip(columns, works, strict=True):
            trained = train_column(context, result_id, column, env, work, extra)
            measured += column_rows(column, trained, metrics)
            best = best_seed(trained.returns, column.rule)
            notes.append(f"{column.name}: seed {best} is {column.rule.text}.")
            if trained.diverged:
                notes.append(f"{column.name}: seeds {list(trained.diverged)} diverged (not pooled).")
        work = works[0]
        seeds = f"0-{work.seeds - 1} per column"
        budget = f"{work.seeds} seeds x {work.episodes} episodes, {work.test_episodes} test episodes per seed"
        return Reproduction(result_id, tuple(measured), seeds, budget, tuple(notes))

    return run


RUNNERS: dict[str, Runner] = {}
"""The IDs this module runs."""


__all__ = ["RUNNERS", "Column", "Trained", "column_rows", "train_column"]
