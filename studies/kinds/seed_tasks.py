"""The seed tasks of one trial's configuration: what a TPE/grid trial and a validation
both hand to :func:`studies.worker.train_seed_batch`, built in one place."""

from __future__ import annotations

import dataclasses
from typing import Any

from studies.engine.context import Context, Experiment
from studies.spec import StudySpec
from studies.worker import SeedTask, checkpoint_key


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


__all__ = ["seed_tasks"]
