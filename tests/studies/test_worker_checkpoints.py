"""A seed task with checkpoints resumes a stored one bit for bit, refuses a foreign one,
and removes its checkpoints once every seed is logged."""

from __future__ import annotations

from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from agents.dqn import DQNTrainer
from lander.config import make_config
from studies.worker import SeedTask, checkpoint_key, train_seed_batch, train_seed_batch_reporting
from tests.agents.test_dqn import SMALL

AGENT = SMALL  # the small DQN of the agents' tests
ENV = make_config("nominal")
SEEDS = [0, 1]
EPISODES = 4


def _task(tmp_path: Path, name: str, checkpoints: bool) -> SeedTask:
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    found = client.get_experiment_by_name(name)
    eid = (
        found.experiment_id
        if found
        else client.create_experiment(name, (tmp_path / "art").absolute().as_uri())
    )
    parent = client.create_run(eid, run_name="parent").info.run_id
    task = SeedTask(
        study=name,
        preset="reward-optimised",
        trial=0,
        seeds=SEEDS,
        agent=AGENT.to_dict(),
        env=ENV.to_dict(),
        episodes=EPISODES,
        loss="area",
        loss_last_n=500,
        test_episodes=0,
        threads=1,
        tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}",
        experiment_id=str(eid),
        parent_run_id=parent,
    )
    if checkpoints:
        task.checkpoint_dir = str(tmp_path / "checkpoints" / checkpoint_key(task))
        task.checkpoint_every_steps = 100
    return task


def test_a_task_resumes_a_stored_checkpoint_to_the_numbers_of_an_unbroken_run(
    tmp_path: Path,
) -> None:
    unbroken = train_seed_batch(_task(tmp_path, "unbroken", checkpoints=False))
    task = _task(tmp_path, "resumed", checkpoints=True)
    assert task.checkpoint_dir is not None
    # a task killed part way: its trainer stopped after 300 steps, the checkpoint kept
    partial = DQNTrainer(AGENT, ENV, SEEDS, EPISODES)
    assert not partial.run(max_steps=300, checkpoint_dir=task.checkpoint_dir)
    resumed = train_seed_batch(task)
    assert resumed.seed_losses == unbroken.seed_losses
    assert resumed.env_steps == unbroken.env_steps
    assert not Path(task.checkpoint_dir).exists()  # spent once every seed is logged


def test_a_checkpoint_of_other_work_in_the_task_folder_is_refused(tmp_path: Path) -> None:
    task = _task(tmp_path, "foreign", checkpoints=True)
    assert task.checkpoint_dir is not None
    other = DQNTrainer(AGENT.replace(gamma=0.5), ENV, SEEDS, EPISODES)
    other.run(max_steps=100, checkpoint_dir=task.checkpoint_dir)
    with pytest.raises(ValueError, match=r"the checkpoint is not this task's: hyperparameters"):
        train_seed_batch(task)
    assert Path(task.checkpoint_dir, "checkpoint.pt").is_file()  # left for the user to see


def test_the_folder_is_named_after_the_work_not_the_trial(tmp_path: Path) -> None:
    a = _task(tmp_path, "names", checkpoints=False)
    b = _task(tmp_path, "names", checkpoints=False)
    b.trial = 7
    assert checkpoint_key(a) == checkpoint_key(b)
    b.episodes = EPISODES + 1
    assert checkpoint_key(a) != checkpoint_key(b)
    b.episodes, b.seeds = EPISODES, [0, 2]
    assert checkpoint_key(a) != checkpoint_key(b)


def test_a_task_reporting_its_progress_trains_the_numbers_of_a_silent_one(
    tmp_path: Path,
) -> None:
    """The progress reports of an unpruned study's seed tasks: one every episode here, each
    the count every seed has reached, and the same seeds' losses as a task that reports
    nothing (the trainer runs in stretches, which continue bit for bit)."""
    silent = train_seed_batch(_task(tmp_path, "silent", checkpoints=False))
    stream = train_seed_batch_reporting(_task(tmp_path, "reporting", False), 1, curves=False)
    reports = []
    while True:
        try:
            reports.append(next(stream))
        except StopIteration as end:
            result = end.value
            break
    assert [r.episodes for r in reports] == [1, 2, 3, 4]
    # progress only: neither losses (the area loss needs 2 episodes) nor curve rows
    assert all(r.seed_losses == {} and r.rows == [] for r in reports)
    assert result.seed_losses == silent.seed_losses
    assert result.env_steps == silent.env_steps
