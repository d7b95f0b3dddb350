"""Ray Tune's side of a population study: the member trainable, the tuner, progress.

:func:`train_member` is a Tune function trainable. It trains the member's K seeds in one
:class:`~agents.dqn.DQNTrainer` inside the trial's own actor (the trial reserves
``threads_per_task`` CPUs and starts no Ray task of its own, so nothing nested waits for
CPUs that its parent holds). Every ``interval_episodes`` it reports the member's score
(the TPE loss on the curves so far) with a checkpoint: the trainer's and the member's
state (:mod:`studies.pbt_member`). PBT's exploit hands a member another member's
checkpoint; the trainable then forks the clone's random streams and applies the
perturbed hyperparameters. At the end it records its seed runs and closes its parent run
(:mod:`studies.kinds.pbt_runs`) before its last report.

Tune's trial ids end in the trial's index (``<prefix>_00003``), which is the member's
index: it names the member's parent run and its random streams, and survives
``Tuner.restore``. Tune's config cannot carry it, since an exploit copies the donor's.
"""

from __future__ import annotations

import contextlib
import logging
import os
import random
import tempfile
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from mlflow.tracking import MlflowClient
from ray import tune
from ray.tune.experiment import Trial
from ray.tune.schedulers import PopulationBasedTraining
from ray.tune.schedulers.pb2 import PB2
from ray.tune.search.basic_variant import BasicVariantGenerator

from agents.dqn import DQNTrainer
from agents.registry import kind_of
from lander.demo_file import load_demonstrations
from lander.vocabulary import CLONED_FROM_METRIC, LOSS
from studies.errors import StudyError
from studies.kind import Progress, ProgressFn
from studies.kinds.pbt_runs import DONE, close_member_run, fail_member_run, run_params
from studies.losses import bootstrap_random_state, trial_loss
from studies.pbt_member import (
    MemberState,
    load_member,
    member_score,
    save_member,
    seed_losses,
    take_over,
    train_to,
)
from studies.pbt_space import TuneSpace, initial_configs
from studies.spec import StudySpec
from studies.worker import SeedTask, record_seeds

#: Tune's metric and time attribute in a member's reports.
SCORE = "score"
EPISODES = "episodes"
#: A member's reports: the donor and episode count of the clone it started from (or -1).
CLONED_FROM = "cloned_from"
CLONED_AT = "cloned_at"


@dataclass
class Watch:
    """A running population's progress function and the clones made so far, as
    ``(member, episodes)`` (those of earlier drivers included)."""

    progress: ProgressFn | None
    clones: set[tuple[int, int]]


#: The live watch of each running study, by name: Tune pickles its callbacks into its
#: experiment state (a restored one is the pickle of the first start), so a callback
#: holds only the name and looks the watch up.
WATCHES: dict[str, Watch] = {}


@dataclass(frozen=True)
class MemberPlan:
    """What every member's trainable needs (plain data: it travels to the trial actors)."""

    spec: StudySpec
    space: TuneSpace
    tracking_uri: str
    experiment_id: str
    scheme: int
    parent_runs: dict[int, str]


def member_index(trial_id: str) -> int:
    """The member of a Tune trial id (``<prefix>_00003`` -> 3)."""
    return int(trial_id.rsplit("_", 1)[-1])


def train_member(config: dict[str, Any], plan: MemberPlan) -> None:
    """The trainable of one member (see the module docstring)."""
    spec = plan.spec
    assert spec.pbt is not None
    torch.set_num_threads(spec.parallel.threads_per_task)
    member = member_index(tune.get_context().get_trial_id())
    run_id = plan.parent_runs[member]
    client = MlflowClient(plan.tracking_uri)
    run = client.get_run(run_id)
    if run.info.status in DONE:  # recorded before a killed driver saw its last report
        loss = run.data.metrics.get(LOSS, float("inf"))
        tune.report({EPISODES: spec.episodes, SCORE: loss, "member": member})
        return
    try:
        _train(config, plan, member, run_id)
    except Exception as exc:
        fail_member_run(client, run_id, f"{type(exc).__name__}: {exc}")
        raise


def _train(config: dict[str, Any], plan: MemberPlan, member: int, run_id: str) -> None:
    spec, space = plan.spec, plan.space
    assert spec.pbt is not None
    params = space.decode(config)
    agent, env = spec.configs(params)
    demos = load_demonstrations(spec.demos) if spec.demos else None
    checkpoint = tune.get_checkpoint()
    # Every report carries the same keys (Tune's CSV log fixes its columns at the first):
    # the clone this trainable started from, or -1.
    cloned = {CLONED_FROM: -1, CLONED_AT: -1}
    if checkpoint is None:
        trainer = DQNTrainer(agent, env, spec.seed_list, spec.episodes, demos)
        state = MemberState(member)
        state.follow(params)
    else:
        with checkpoint.as_directory() as folder:
            trainer, state = load_member(folder, demos)
        donor = state.member
        state = take_over(trainer, state, member, spec.pbt.interval_episodes, agent, params)
        if donor != member:  # every clone, also those a later clone overwrites in the lineage
            client = MlflowClient(plan.tracking_uri)
            history = client.get_metric_history(run_id, CLONED_FROM_METRIC)
            if all(m.step != state.episodes for m in history):  # not a restart of the clone
                client.log_metric(run_id, CLONED_FROM_METRIC, donor, step=state.episodes)
            cloned = {CLONED_FROM: donor, CLONED_AT: state.episodes}
    started = int(time.time() * 1000)
    t0 = time.perf_counter()
    for milestone in spec.pbt.milestones(spec.episodes):
        if milestone <= state.episodes:
            continue
        train_to(trainer, milestone)
        state.episodes = milestone
        score = member_score(
            spec, member, seed_losses(trainer, milestone, spec.loss, spec.loss_last_n)
        )
        state.scores.append({"episodes": milestone, "member": member, SCORE: score})
        report = {EPISODES: milestone, SCORE: score, "member": member, **cloned}
        if milestone >= spec.episodes:
            report[SCORE] = _record(plan, member, run_id, trainer, state, params, started, t0)
            tune.report(report)
            return
        with tempfile.TemporaryDirectory() as folder:
            save_member(trainer, state, folder)
            tune.report(report, checkpoint=tune.Checkpoint.from_directory(folder))


def _record(
    plan: MemberPlan,
    member: int,
    run_id: str,
    trainer: DQNTrainer,
    state: MemberState,
    params: dict[str, Any],
    started: int,
    t0: float,
) -> float:
    """The member's seed runs and its parent run; returns its loss (inf: failed)."""
    spec = plan.spec
    kind = kind_of(spec.agent.preset)
    logged = run_params(spec, params, trainer.config.to_dict())
    task = SeedTask(
        study=spec.name,
        preset=spec.agent.preset,
        trial=member,
        seeds=list(trainer.seeds),
        agent=trainer.config.to_dict(),
        env=trainer.env_config.to_dict(),
        episodes=spec.episodes,
        loss=spec.loss,
        loss_last_n=spec.loss_last_n,
        test_episodes=spec.test_episodes,
        threads=spec.parallel.threads_per_task,
        tracking_uri=plan.tracking_uri,
        experiment_id=plan.experiment_id,
        parent_run_id=run_id,
        demos=spec.demos,
        test_env=dict(spec.test_env),
        run_params=logged,
        scheme=plan.scheme,
    )
    assert kind.checkpoints is not None
    result = record_seeds(
        task, kind, trainer.env_config, kind.checkpoints.output(trainer), started, t0
    )
    client = MlflowClient(plan.tracking_uri)
    reason = None
    loss = None
    if result.diverged:
        reason = "diverged: " + ", ".join(
            f"seed {s} at episode {e}" for s, e in sorted(result.diverged.items())
        )
    else:
        b = spec.bootstrap
        loss = trial_loss(
            [result.seed_losses[s] for s in spec.seed_list],
            bootstrap_random_state(spec.sampler.seed, member),
            method=b.method,
            n_resamples=b.n_resamples,
            confidence=b.confidence,
        )
    close_member_run(client, run_id, state, logged, result.seed_losses, loss, reason)
    return float("inf") if loss is None else loss.value


class MemberFailed(StudyError):
    """A member's trainable raised: the driver stops (see :class:`PopulationCallback`)."""

    def __init__(self, member: int) -> None:
        super().__init__(f"member {member} failed")
        self.member = member


class PopulationCallback(tune.Callback):
    """The population's progress for the CLI's bar (episodes trained of all members), and
    a stop when a member fails: synchronous PBT waits at every interval for every member
    still alive, and a member that errors after the others reached the interval would
    leave them waiting for ever (Tune re-checks the barrier only when a result arrives).
    The stop leaves every checkpoint in place; a rerun goes on without the failed member.
    """

    def __init__(self, study: str, population: int, episodes: int) -> None:
        self.study, self.population, self.episodes = study, population, episodes
        self.failed: int | None = None

    def on_trial_error(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
        self.failed = member_index(trial.trial_id)

    def on_step_end(self, iteration: int, trials: list[Any], **info: Any) -> None:
        if self.failed is not None:
            failed, self.failed = self.failed, None
            raise MemberFailed(failed)

    def on_trial_result(
        self, iteration: int, trials: list[Any], trial: Any, result: dict[str, Any], **info: Any
    ) -> None:
        watch = WATCHES.get(self.study)
        if watch is not None and int(result.get(CLONED_AT, -1)) >= 0:
            watch.clones.add((member_index(trial.trial_id), int(result[CLONED_AT])))
        self.show(trials)

    def on_trial_complete(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
        self.show(trials)

    def show(self, trials: list[Any]) -> None:
        watch = WATCHES.get(self.study)
        if watch is None or watch.progress is None:
            return
        results = [t.last_result or {} for t in trials]
        done = sum(min(int(r.get(EPISODES, 0)), self.episodes) for r in results)
        # Each member's latest score, on its curve so far: the lowest is the member leading
        # now, which can be worse than an earlier leader's (not a best so far).
        scores = [float(r[SCORE]) for r in results if SCORE in r]
        leading = min(scores, default=float("inf"))
        watch.progress(
            Progress(
                "population",
                done,
                self.population * self.episodes,
                unit="episode",
                details={
                    "running": str(sum(t.status == "RUNNING" for t in trials)),
                    "clones": str(len(watch.clones)),
                    "leading": "-" if leading == float("inf") else f"{leading:.3f}",
                },
            )
        )


class _Resumable:
    """Synchronous PBT that is deterministic and stays synchronous across ``Tuner.restore``.

    - Every perturbation draws from streams seeded by the spec's sampler seed and the
      synchronisation point, so the same population makes the same moves, also when a
      killed driver's rerun redoes one.
    - Tune pickles its scheduler when the experiment starts and keeps none of its state:
      a restored scheduler would know nothing of where the members stand, perturb at
      whatever episode each reports first, and start every member at once. Here each
      restored member's state is taken from its last report (the episode of its last
      checkpoint). The members of a stopped synchronous population stand at one
      synchronisation point, or some at it and the rest one interval behind; the next
      point is the lowest member's plus one interval, and the members already there are
      held paused until the rest arrive.
    - It never waits for ever: should every member stand paused with none chosen to run,
      the member furthest behind runs on.
    """

    _restored = False

    def __init__(self, *args: Any, seed: int, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._seed = seed

    def on_trial_add(self, tune_controller: Any, trial: Any) -> None:
        super().on_trial_add(tune_controller, trial)  # type: ignore[misc]
        result = trial.last_result or {}
        if EPISODES in result and SCORE in result:
            state = self._trial_state[trial]  # type: ignore[attr-defined]
            self._save_trial_state(state, result[EPISODES], result, trial)  # type: ignore[attr-defined]
            state.last_perturbation_time = result[EPISODES]
            self._restored = True

    def _synchronise(self, tune_controller: Any) -> None:
        """After a restore: the next synchronisation point, and the members at it held."""
        self._restored = False
        live = tune_controller.get_live_trials()
        times = {t: self._trial_state[t].last_train_time for t in live}  # type: ignore[attr-defined]
        if not times:
            return
        point = min(times.values()) + self._perturbation_interval  # type: ignore[attr-defined]
        self._next_perturbation_sync = point
        for trial, at in times.items():
            if at >= point and trial.status == Trial.PENDING:
                tune_controller._set_trial_status(trial, Trial.PAUSED)

    def _quantiles(self) -> Any:
        # Called once per synchronous perturbation, before its draws.
        point = int(self._next_perturbation_sync)
        random.seed(f"lander-pbt:{self._seed}:{point}")
        np.random.seed(np.random.SeedSequence([self._seed, point]).generate_state(1)[0])  # noqa: NPY002
        return super()._quantiles()  # type: ignore[misc]

    def choose_trial_to_run(self, tune_controller: Any) -> Any:
        if self._restored:
            self._synchronise(tune_controller)
        chosen = super().choose_trial_to_run(tune_controller)  # type: ignore[misc]
        if chosen is not None:
            return chosen
        trials = tune_controller.get_trials()
        if any(t.status == Trial.RUNNING for t in trials):
            return None
        waiting = [t for t in trials if t.status in (Trial.PENDING, Trial.PAUSED)]
        return min(waiting, key=lambda t: (t.last_result or {}).get(EPISODES, 0), default=None)


class SynchronousPBT(_Resumable, PopulationBasedTraining):
    """Tune's synchronous PBT (see :class:`_Resumable`)."""


class SynchronousPB2(_Resumable, PB2):
    """Tune's synchronous PB2 (see :class:`_Resumable`)."""


def make_tuner(plan: MemberPlan, path: Path) -> tune.Tuner:
    """A new tuner for the plan's population, or the stored one at ``path`` restored."""
    spec = plan.spec
    assert spec.pbt is not None
    trainable = tune.with_resources(
        tune.with_parameters(train_member, plan=plan), {"cpu": spec.parallel.threads_per_task}
    )
    if tune.Tuner.can_restore(str(path)):
        return tune.Tuner.restore(
            str(path), trainable, resume_unfinished=True, resume_errored=False
        )
    p = spec.pbt
    common: dict[str, Any] = {
        "time_attr": EPISODES,
        "metric": SCORE,
        "mode": "min",
        "perturbation_interval": p.interval_episodes,
        "quantile_fraction": p.quantile,
        "synch": True,
        "custom_explore_fn": plan.space.clip,
        "seed": spec.sampler.seed,
    }
    if p.scheduler == "pb2":
        scheduler: Any = SynchronousPB2(hyperparam_bounds=plan.space.mutations(), **common)
    else:
        scheduler = SynchronousPBT(
            hyperparam_mutations=plan.space.mutations(),
            resample_probability=p.resample_probability,
            perturbation_factors=p.perturbation_factors,
            **common,
        )
    configs = initial_configs(plan.space, p.population, spec.sampler.seed)
    return tune.Tuner(
        trainable,
        param_space=dict.fromkeys(configs[0]),  # each member's values: its point
        tune_config=tune.TuneConfig(
            scheduler=scheduler,
            num_samples=p.population,
            search_alg=BasicVariantGenerator(points_to_evaluate=configs),
            reuse_actors=True,
        ),
        run_config=tune.RunConfig(
            name=path.name,
            storage_path=str(path.parent),
            stop={EPISODES: spec.episodes},
            verbose=0,
            checkpoint_config=tune.CheckpointConfig(num_to_keep=3),
            failure_config=tune.FailureConfig(max_failures=0),
            callbacks=[PopulationCallback(spec.name, p.population, spec.episodes)],
        ),
    )


@contextlib.contextmanager
def quiet_tune(study: str, watch: Watch) -> Iterator[None]:
    """While Tune runs: its console output and PB2's fit warnings off (our progress bar
    on, through ``watch``), and the global random streams, which the scheduler reseeds at
    every perturbation (:class:`_Resumable`), kept as they were (all restored after)."""
    # Tune's old console output (off at verbose = 0), and Ray's print of the errors of the
    # members still running when a failed member stops the driver (the kind says why).
    quiet = {"RAY_AIR_NEW_OUTPUT": "0", "RAY_IGNORE_UNHANDLED_ERRORS": "1"}
    saved_env = {k: os.environ.get(k) for k in quiet}
    os.environ.update(quiet)
    loggers = [logging.getLogger(n) for n in ("ray.tune", "ray.train", "ray.air")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:  # a member's failure is told by the kind, in one line
        lg.setLevel(logging.CRITICAL)
    py_state, np_state = random.getstate(), np.random.get_state()  # noqa: NPY002
    WATCHES[study] = watch
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", module="sklearn")  # PB2's GP fits, each interval
            yield
    finally:
        WATCHES.pop(study, None)
        random.setstate(py_state)
        np.random.set_state(np_state)  # noqa: NPY002
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


__all__ = [
    "EPISODES",
    "SCORE",
    "WATCHES",
    "MemberFailed",
    "MemberPlan",
    "PopulationCallback",
    "SynchronousPB2",
    "SynchronousPBT",
    "Watch",
    "make_tuner",
    "member_index",
    "quiet_tune",
    "train_member",
]
