"""The seed tasks of one trial's configuration: what a TPE/grid trial and a validation
both hand to the worker (:func:`studies.worker.train_seed_batch`), built in one place, with the unit
each runs as and how far their training is shown on the progress bar.

A seed task of an agent whose trainer can stop and go on (DQN) runs as a streaming unit
that reports every ``episodes // PROGRESS_REPORTS`` episodes even when nothing prunes, so
that an hours-long trial's bar says how far it is (``training=41%``). Reporting trains in
stretches of the resumable trainer, which continue bit for bit: the numbers are those of
one uninterrupted run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Hashable, Mapping, Sequence
from typing import Any, Protocol

from agents.registry import kind_of
from studies.engine.context import Context, Experiment
from studies.kind import Unit
from studies.spec import StudySpec
from studies.worker import (
    CurveReport,
    SeedTask,
    checkpoint_key,
    train_seed_batch,
    train_seed_batch_reporting,
)

#: How many progress reports a seed task sends over its training, at most.
PROGRESS_REPORTS = 50


def seed_tasks(
    spec: StudySpec,
    ctx: Context,
    experiment: Experiment,
    *,
    trial: int,
    seeds: list[int],
    agent: dict[str, Any],
    env: dict[str, Any],
    parent_run_id: str,
    run_params: dict[str, str],
    episodes: int | None = None,
    test_episodes: int | None = None,
) -> list[SeedTask]:
    """``seeds`` in batches of ``[parallel] seeds_per_task``, with the spec's loss, tests,
    threads and checkpoints (default episodes and test episodes: the spec's)."""
    par = spec.parallel
    tasks = []
    for start in range(0, len(seeds), par.seeds_per_task):
        task = SeedTask(
            study=spec.name,
            preset=spec.agent.preset,
            trial=trial,
            seeds=seeds[start : start + par.seeds_per_task],
            agent=agent,
            env=env,
            episodes=spec.episodes if episodes is None else episodes,
            loss=spec.loss,
            loss_last_n=spec.loss_last_n,
            test_episodes=spec.test_episodes if test_episodes is None else test_episodes,
            threads=par.threads_per_task,
            tracking_uri=ctx.tracking_uri,
            experiment_id=experiment.id,
            parent_run_id=parent_run_id,
            demos=spec.demos,
            test_env=dict(spec.test_env),
            run_params=run_params,
            scheme=experiment.scheme,
        )
        if par.checkpoint_every_steps > 0:
            folder = ctx.root.absolute() / "checkpoints" / spec.name / checkpoint_key(task)
            task = dataclasses.replace(
                task, checkpoint_dir=str(folder), checkpoint_every_steps=par.checkpoint_every_steps
            )
        tasks.append(task)
    return tasks


def seed_unit(
    task: SeedTask, trials: tuple[Hashable, ...], threads: float, prune_every: int | None = None
) -> Unit:
    """The unit that trains ``task``: streaming its learning curve every ``prune_every``
    episodes to a pruner (paced, so that a cancel lands between two reports), else its
    progress when the agent's trainer can stop and go on, else a plain task."""
    if prune_every is not None:
        return Unit(train_seed_batch_reporting, (task, prune_every), trials, threads, paced=True)
    if kind_of(task.preset).checkpoints is None:
        return Unit(train_seed_batch, (task,), trials, threads)
    every = max(1, task.episodes // PROGRESS_REPORTS)
    return Unit(train_seed_batch_reporting, (task, every, False), trials, threads)


class TrainingJob(Protocol):
    """A trial or validation in flight, as :func:`mark_reported` and
    :func:`training_detail` read it."""

    @property
    def units(self) -> Sequence[Unit]: ...

    reported: dict[int, int]
    """Unit index -> the episode count its last report reached."""


def mark_reported(job: TrainingJob, unit: Unit, report: Any) -> int:
    """Note the episode count a streaming seed unit of ``job`` reported; return the
    unit's index in ``job.units``."""
    assert isinstance(report, CurveReport)
    index = next(i for i, u in enumerate(job.units) if u is unit)
    job.reported[index] = report.episodes
    return index


def training_detail(jobs: Mapping[int, TrainingJob], episodes: int) -> dict[str, str]:
    """How far the jobs in flight have trained, for the bar: per job whose units report
    (in the order of their numbers), the share of its seed units' ``episodes`` done, as
    ``{"training": "41%,3%"}`` (empty when none reports)."""
    live = [job for _, job in sorted(jobs.items()) if job.units and job.units[0].streaming]
    shares = [sum(job.reported.values()) / (len(job.units) * episodes) for job in live]
    return {"training": ",".join(f"{100 * share:.0f}%" for share in shares)} if live else {}


__all__ = [
    "PROGRESS_REPORTS",
    "TrainingJob",
    "mark_reported",
    "seed_tasks",
    "seed_unit",
    "training_detail",
]
