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

import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.config import PRESETS
from lander.vocabulary import (
    CURVE_FILE,
    FUEL,
    PARAM_PREFIX,
    RUN_SEED,
    RUN_TRIAL,
    TAG_FAIL_REASON,
    TAG_KIND,
    TAG_PARENT,
    TAG_SEED,
    TAG_TRIAL,
    TERMINAL_METRICS,
    TEST_FILE,
    XY_POSITION,
    XY_VELOCITY,
    Z_POSITION,
    Z_VELOCITY,
)
from studies.reproduce.catalogue import CATALOGUE, study_name
from studies.reproduce.result import Reproduction, RunContext, Runner
from studies.reproduce.retest import retest
from studies.reproduce.selection import Rule, best_seed
from studies.reproduce.table import Measured
from studies.stores import quiet_artifact_downloads
from studies.validation import seeds_text

CHECKPOINT_EVERY_STEPS = 100_000
"""Environment steps between the checkpoints of a seed task (a few minutes of work)."""
CPUS = 2
"""The seeds of a trial are split into this many batched tasks (this machine's cores)."""
APPENDIX_A_TEST_STATE: dict[str, Any] = {
    "init_distribution": "normal",
    "init_position_mean_m": [1000.0, 1000.0, 2500.0],
    "init_position_std_m": 0.0,
    "init_velocity_mean_mps": [-60.0, 30.0, -90.0],
    "init_velocity_std_mps": 0.0,
    "init_mass_mean_kg": 2000.0,
    "init_mass_std_kg": 0.0,
}
"""§A.3 tests from one fixed initial state, with the disturbances only."""
CI_SEED = 0
"""The bootstrap of the pooled row's interval uses this generator seed (reproducible)."""


@dataclass(frozen=True)
class TableSetup:
    """How a table's thesis columns become the trials of one grid study."""

    result_id: str
    preset: str
    """The study's base preset (the first column's, when the columns are presets)."""
    key: str
    """The grid parameter that tells the columns apart (``preset``, ``k_demo``, ...)."""
    columns: Mapping[str, Any]
    """Thesis column -> the value of ``key`` that makes it."""
    env: Mapping[str, Any] = field(default_factory=dict)
    """``scenario`` and environment overrides (``observation`` among them)."""
    extra: Mapping[str, Any] = field(default_factory=dict)
    """More spec fields (``batch_total``, ``test_env``, ``agent``)."""
    seeds_per_task: int = 8
    """Seeds batched in one task (8: DQN's batching plateau; 1 for PPO)."""
    metrics: tuple[str, ...] = TERMINAL_METRICS


@dataclass(frozen=True)
class Trained:
    """What a trial's seeds left in MLflow."""

    returns: dict[int, np.ndarray]
    """Seed -> its training returns, episode by episode (diverged seeds absent)."""
    tests: dict[int, pd.DataFrame]
    """Seed -> its test episodes' terminal states."""
    diverged: tuple[int, ...] = ()
    runs: dict[int, str] = field(default_factory=dict)
    """Seed -> its MLflow run (finished seeds)."""
    retested: str | None = None
    """How tests that lacked a metric were flown again (:mod:`studies.reproduce.retest`)."""


def kept_schedule(n_eps: int, episodes: int, full_episodes: int) -> int:
    """N_eps (Eq. 2.11) for a run of ``episodes`` that keeps the shape of the thesis's
    schedule over ``full_episodes``: epsilon reaches its floor at the same fraction of the
    run (a cut budget with the full N_eps would end still exploring)."""
    if episodes >= full_episodes:
        return n_eps
    return max(1, round(n_eps * episodes / full_episodes))


def _agent(setup: TableSetup, scale: str, episodes: int) -> dict[str, Any]:
    """The spec's ``[agent]`` of ``setup`` at ``scale``: at a scale that cuts the thesis's
    episodes, epsilon's schedule cut alike (:func:`kept_schedule`)."""
    agent: dict[str, Any] = {"preset": setup.preset, **dict(setup.extra.get("agent", {}))}
    full = CATALOGUE[setup.result_id].work["full"][0].count("episodes")
    overrides = dict(agent.get("overrides", {}))
    if setup.preset not in PRESETS or setup.key == "preset" or episodes >= full:
        return agent  # no epsilon (PPO), a preset per column (each its own N_eps), or no cut
    n_eps = int(overrides.get("eps_decay_episodes", PRESETS[setup.preset].eps_decay_episodes))
    overrides["eps_decay_episodes"] = kept_schedule(n_eps, episodes, full)
    return {**agent, "overrides": overrides}


def study_spec(setup: TableSetup, scale: str, demos: str | None) -> dict[str, Any]:
    """The grid spec of ``setup`` at ``scale``: one trial per column, side by side."""
    entry = CATALOGUE[setup.result_id]
    work = entry.work[scale][0]  # type: ignore[index]
    seeds, episodes, tests = (
        work.count("seeds"),
        work.count("episodes"),
        work.count("test episodes"),
    )
    rule = next(iter(entry.selection.values()))
    env = dict(setup.env)
    scenario = env.pop("scenario", None)
    spec: dict[str, Any] = {
        "name": study_name(setup.result_id, scale),
        "kind": "grid",
        "seeds": seeds,
        "episodes": episodes,
        "test_episodes": tests,
        # the study's value follows the first column's rule; each column's agent is picked
        # by its own rule from the curves below, whatever the study's value says
        "loss": rule.loss or "reward",
        "loss_last_n": rule.last_n,
        "agent": _agent(setup, scale, episodes),
        "env": {"overrides": env, **({"scenario": scenario} if scenario else {})},
        "grid": {setup.key: list(setup.columns.values())},
        "parallel": {
            "trials_in_flight": min(len(setup.columns), CPUS),
            "seeds_per_task": min(setup.seeds_per_task, seeds),
            "threads_per_task": 1,
            "checkpoint_every_steps": CHECKPOINT_EVERY_STEPS,
        },
        **{k: v for k, v in setup.extra.items() if k != "agent"},
    }
    if demos is not None:
        spec["demos"] = demos
    return spec


def train_columns(context: RunContext, setup: TableSetup) -> dict[str, Trained]:
    """Train and test every column of ``setup`` (resuming what ran); read them back."""
    from studies.engine import StudyDriver, SweepOptions
    from studies.reproduce.demonstrations import demo_file
    from studies.spec import parse_spec
    from studies.stores import default_storage, default_tracking_uri

    root = context.stores
    root.mkdir(parents=True, exist_ok=True)
    demos = str(demo_file(context)) if CATALOGUE[setup.result_id].demonstrations else None
    spec = parse_spec(
        study_spec(setup, context.scale, demos), f"lander reproduce {setup.result_id}"
    )
    uri = default_tracking_uri(root)
    options = SweepOptions(
        storage=default_storage(root), tracking_uri=uri, ray_address=context.ray_address, root=root
    )
    driver = StudyDriver(spec, options)
    if not driver.trials.nothing_to_run():
        driver.run(context.staged(f"Table {setup.result_id}"))
    by_value = read_trials(uri, spec.name, setup.key)
    missing = [c for c, v in setup.columns.items() if str(v) not in by_value]
    if missing:
        reasons = _fail_reasons(uri, spec.name)
        why = f": {reasons[0]}" if reasons else "; rerun the same command to resume"
        raise RuntimeError(f"study {spec.name!r}: no finished trial for {missing}{why}")
    phase = f"Table {setup.result_id}: tests flown again from stored networks"

    def report(done: int, total: int) -> None:
        context.report(phase, done, total, "seed")

    return {
        column: retest(uri, spec, {setup.key: value}, by_value[str(value)], setup.metrics, report)
        for column, value in setup.columns.items()
    }


def read_trials(tracking_uri: str, name: str, key: str | None = None) -> dict[str, Trained]:
    """Every finished trial's seeds, keyed by the trial's value of the parameter ``key``
    (None: by trial number)."""
    from mlflow.tracking import MlflowClient

    quiet_artifact_downloads()
    client = MlflowClient(tracking_uri)
    experiment = client.get_experiment_by_name(name)
    if experiment is None:
        raise RuntimeError(f"experiment {name!r} is missing after its study ran")
    eid = experiment.experiment_id
    parents = client.search_runs(
        [eid], f"tags.`{TAG_KIND}` = '{RUN_TRIAL}' and attributes.status = 'FINISHED'"
    )
    out: dict[str, Trained] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for parent in parents:
            value = (
                parent.data.tags[TAG_TRIAL]
                if key is None
                else parent.data.params.get(f"{PARAM_PREFIX}{key}")
            )
            if value is None or value in out:
                continue
            out[value] = _seeds_of(client, eid, parent.info.run_id, tmp)
    return out


def _fail_reasons(tracking_uri: str, name: str) -> list[str]:
    """Why the study's failed trials failed, as their runs record it."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri)
    experiment = client.get_experiment_by_name(name)
    if experiment is None:
        return []
    failed = client.search_runs([experiment.experiment_id], f"tags.`{TAG_KIND}` = '{RUN_TRIAL}'")
    return sorted({r.data.tags[TAG_FAIL_REASON] for r in failed if TAG_FAIL_REASON in r.data.tags})


def _seeds_of(client: Any, eid: str, parent: str, tmp: str) -> Trained:
    query = f"tags.`{TAG_PARENT}` = '{parent}' and tags.`{TAG_KIND}` = '{RUN_SEED}'"
    returns: dict[int, np.ndarray] = {}
    tests: dict[int, pd.DataFrame] = {}
    runs: dict[int, str] = {}
    diverged: list[int] = []
    for run in client.search_runs([eid], query, max_results=10_000):
        seed = int(run.data.tags[TAG_SEED])
        if run.info.status != "FINISHED":
            diverged.append(seed)
            continue
        folder = Path(tmp) / run.info.run_id
        folder.mkdir()
        curve = pd.read_parquet(client.download_artifacts(run.info.run_id, CURVE_FILE, str(folder)))
        returns[seed] = curve["return"].to_numpy(dtype=np.float64)
        tests[seed] = pd.read_parquet(
            client.download_artifacts(run.info.run_id, TEST_FILE, str(folder))
        )
        runs[seed] = run.info.run_id
    return Trained(
        dict(sorted(returns.items())),
        dict(sorted(tests.items())),
        tuple(sorted(diverged)),
        dict(sorted(runs.items())),
    )


def _stats(values: pd.Series) -> dict[str, float]:
    x = values.to_numpy(dtype=np.float64)
    # population std (ddof = 0), as lander.stats' terminal tables use
    return {
        "mean": float(x.mean()),
        "min": float(x.min()),
        "max": float(x.max()),
        "std": float(x.std()),
    }


def mean_ci(per_seed: Sequence[float]) -> tuple[float, float] | None:
    """The 95 % bootstrap interval of the mean over seeds (None for a single seed)."""
    from studies.losses import trial_loss

    if len(per_seed) < 2:
        return None
    loss = trial_loss(per_seed, np.random.default_rng(CI_SEED))
    return (loss.ci_low, loss.ci_high)


def column_rows(
    column: str, rule: Rule, trained: Trained, metrics: Sequence[str] = TERMINAL_METRICS
) -> tuple[int, list[Measured]]:
    """The seed ``rule`` picks and the rows of every metric of one column: that seed's
    test episodes, then all seeds' pooled (with the 95 % interval of the seed means), a row
    that a column of one seed leaves out (it would repeat the seed's)."""
    if not trained.returns:
        raise RuntimeError(f"{column}: every seed diverged; nothing to test")
    best = best_seed(trained.returns, rule)
    pooled = pd.concat(list(trained.tests.values()), ignore_index=True)
    rows = []
    for metric in metrics:
        per_seed = [float(t[metric].astype(float).mean()) for t in trained.tests.values()]
        chosen = trained.tests[best][metric]
        rows.append(
            Measured(metric, _stats(chosen), f"ours: seed {best}", column, episodes=len(chosen))
        )
        if len(per_seed) > 1:
            rows.append(
                Measured(
                    metric,
                    _stats(pooled[metric]),
                    f"ours: {len(per_seed)} seeds pooled",
                    column,
                    mean_ci(per_seed),
                )
            )
    return best, rows


def _landing_counts(result_id: str, column: str, best: int, trained: Trained) -> list[Measured]:
    """The counts of landed and never-landed test episodes the thesis states in its text
    (Table 5.4, Table A.3), for the chosen seed."""
    from studies.reproduce.thesis import thesis_data

    wanted = {r.metric for r in thesis_data().table(result_id).text if r.column == column}
    landed = trained.tests[best]["landed"].astype(bool)
    counts = {"landed": int(landed.sum()), "not_landed": int((~landed).sum())}
    label = f"ours: seed {best}, of {len(landed)}"
    return [
        Measured(m, {"count": counts[m]}, label, column, episodes=len(landed))
        for m in sorted(wanted & set(counts))
    ]


def table_runner(setup: TableSetup) -> Runner:
    """The runner of a table of trained columns."""

    def run(context: RunContext) -> Reproduction:
        entry = CATALOGUE[setup.result_id]
        trained = train_columns(context, setup)
        measured: list[Measured] = []
        notes: list[str] = []
        for column, result in trained.items():
            rule = entry.selection.get(column, entry.selection.get(""))
            assert rule is not None, f"{setup.result_id}: no selection rule for {column!r}"
            best, rows = column_rows(column, rule, result, setup.metrics)
            measured += rows + _landing_counts(entry.id, column, best, result)
            notes.append(f"{column or 'the agent'}: seed {best} is {rule.text}.")
            if result.retested is not None:
                notes.append(result.retested)
            if result.diverged:
                notes.append(f"{column}: seeds {list(result.diverged)} diverged (not pooled).")
        work = entry.work[context.scale][0]  # type: ignore[index]
        seeds = seeds_text(range(work.count("seeds")))
        seeds += " per column" if len(trained) > 1 else ""
        budget = (
            f"{work.counted('seeds')} x {work.count('episodes')} training episodes, "
            f"{work.count('test episodes')} test episodes per seed"
        )
        return Reproduction(setup.result_id, tuple(measured), seeds, budget, tuple(notes))

    return run


SETUPS: tuple[TableSetup, ...] = (
    TableSetup(
        "4.4",
        "area-optimised",
        "preset",
        {"area-optimised": "area-optimised", "reward-optimised": "reward-optimised"},
        {"observation": "shaped"},
    ),
    TableSetup(
        "4.7",
        "raw-area",
        "preset",
        {"area-optimised": "raw-area", "reward-optimised": "raw-reward"},
        {"observation": "raw"},
    ),
    TableSetup(
        "5.4",
        "reward-optimised",
        "k_demo",
        {"k_demo = 0": 0, "k_demo = 26": 26},
        {"scenario": "demonstrations", "observation": "raw"},
        {"batch_total": 104},
    ),
    TableSetup(
        "A.3",
        "raw-reward",
        "env.target_velocity_profile",
        {"": "polynomial"},
        {"scenario": "appendix-a"},
        {"test_env": APPENDIX_A_TEST_STATE},
        metrics=(XY_POSITION, XY_VELOCITY, Z_POSITION, Z_VELOCITY, FUEL),
    ),
    TableSetup(
        "4.5",
        "ppo-gaudet",
        "preset",
        {"PPO": "ppo-gaudet"},
        seeds_per_task=1,
    ),
)


RUNNERS: dict[str, Runner] = {s.result_id: table_runner(s) for s in SETUPS}
"""The IDs this module runs."""


__all__ = [
    "RUNNERS",
    "SETUPS",
    "TableSetup",
    "Trained",
    "column_rows",
    "kept_schedule",
    "read_trials",
    "study_spec",
    "table_runner",
    "train_columns",
]
