"""The TPE and grid study kinds: Optuna ask/tell over trials of seed batches.

For every trial the kind asks Optuna for parameters, opens the trial's MLflow parent run
and hands the engine one unit per ``seeds_per_task`` seeds (:func:`studies.worker.
train_seed_batch`, each batch trained together). It keeps ``trials_in_flight`` trials
running, and when every unit of a trial is back it reduces the seed losses to the trial
loss (upper end of the bootstrap CI), tells Optuna and closes the parent run. Resuming
keeps finished trials; trials a killed or stopped driver left RUNNING are failed, marked
``interrupted`` and their parameters re-enqueued, so nothing counts twice.

With ``[parallel] trials_per_program = P`` > 1 (or a ``device`` other than the CPU) the
kind asks P trials at once (TPE with ``constant_liar``, so that the P differ; a grid's
next P points), opens each trial's parent run and hands the engine one population unit
per ``seeds_per_task`` seeds that carries all P trials (:func:`studies.population_task.
train_population`, one Ray task, with one GPU on ``cuda``); when the units are back every
trial is scored and told as above. ``trials_in_flight`` still counts trials (at least one
program runs). A killed driver's program is recovered as any running trials are: each of
its trials is failed, marked ``interrupted`` and re-enqueued, and the re-asked trials run
as a program again.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import optuna
from optuna.exceptions import UpdateFinishedTrialError
from optuna.trial import FrozenTrial, TrialState

from agents.population_types import PopulationBounds
from lander.vocabulary import TAG_PARENT, TAG_PRUNED
from studies.engine.ray_runtime import DeviceUnit, check_gpus
from studies.kind import Outcome, Progress, Unit, UnitKind
from studies.kinds.optuna_study import (
    ask_new,
    check_demonstrations,
    counted,
    grid_done,
    load_study,
    tell,
)
from studies.kinds.seed_tasks import mark_reported, seed_tasks, seed_unit, training_detail
from studies.kinds.trial_runs import close_interrupted_run, close_trial_run, open_trial_run
from studies.losses import bootstrap_random_state, trial_loss
from studies.population_task import PopulationTask, population_bounds, train_population
from studies.pruning import CURVE_PRUNERS
from studies.spec import StudySpec
from studies.stores import mask_url
from studies.worker import (
    CurveReport,
    SeedTaskResult,
    record_partial,
)

if TYPE_CHECKING:
    from studies.engine.context import Context


Opened = tuple[optuna.Trial, str, dict[str, str], Any, Any]
"""An asked trial with its parent run open: trial, run id, params as logged, agent, env."""


@dataclass
class SweepSummary:
    study_name: str
    storage: str
    tracking_uri: str
    experiment_id: str
    finished: int
    best_value: float | None
    best_params: dict[str, Any] = field(default_factory=dict)
    stopped: str | None = None
    """Why the study ended before its trial count (e.g. no unseen configuration left)."""
    pruned: int = 0
    """Of the trials that count, how many the pruner stopped."""
    failed: int = 0
    """Of the trials that count, how many failed (crashed or diverged)."""


@dataclass
class TrialJob:
    """A trial in flight: its units (seed batches) and what came back of them."""

    trial: optuna.Trial
    run_id: str
    units: list[Unit]
    results: list[SeedTaskResult] = field(default_factory=list)
    error: str | None = None
    refs: list[Any] = field(default_factory=list)
    reports: dict[int, dict[int, dict[int, float]]] = field(default_factory=dict)
    """Episodes -> unit index -> the seed losses that unit reported there (pruning)."""
    pruned_at: int | None = None
    """The episode count at which the pruner stopped the trial."""
    rows: dict[int, list[dict[str, Any]]] = field(default_factory=dict)
    """Unit index -> the curve rows its reports carried (a cancelled unit's curves)."""
    reported: dict[int, int] = field(default_factory=dict)
    """Unit index -> the last episode count it reported."""
    waves: list[int] = field(default_factory=list)
    """Seed waves: the number of units in each wave, in order (one wave: all units)."""
    launched: int = 0
    """How many of ``units`` have been handed to the engine."""
    seeds_reported: set[int] = field(default_factory=set)
    """Seed indices already reported to a seed-level pruner."""
    """The units' Ray refs, for a caller that submits them itself."""


class OptunaKind(UnitKind):
    """A ``tpe`` or ``grid`` study (see the module docstring)."""

    uses_storage = True

    def __init__(self, spec: StudySpec, n_trials: int | None = None) -> None:
        self.spec = spec
        self.name = spec.name
        self.tag = spec.kind
        self.storage_url = spec.storage
        self.tracking_uri = spec.tracking_uri
        self.n_trials = n_trials or spec.total_trials
        self.jobs: dict[Any, TrialJob] = {}
        """Trials in flight, by number."""
        self.stopped: str | None = None
        self.seeds_done = 0
        self.t0: float | None = None
        self.bounds: PopulationBounds | None = None
        """What the study's padded programs pad to (made at the first program)."""

    def check(self) -> None:
        check_demonstrations(self.spec)

    def open(self, ctx: Context) -> None:
        assert ctx.storage_url is not None  # the engine opens a storage for this kind
        self.ctx = ctx
        self.storage_shown = mask_url(ctx.storage_url)
        self.study = load_study(self.spec, ctx.storage, ctx.storage_url)
        self.experiment = ctx.experiment()

    # ---------------------------------------------------------------- counts

    def counted(self) -> int:
        """How many trials of the study count (see :func:`~studies.kinds.optuna_study.counted`)."""
        assert self.study is not None
        return len(counted(self.study.get_trials(deepcopy=False)))

    def failed(self) -> int:
        """How many of the trials that count failed (crashed or diverged)."""
        assert self.study is not None
        return sum(t.state == TrialState.FAIL for t in counted(self.study.get_trials()))

    def pruned(self) -> int:
        """How many trials the pruner stopped."""
        assert self.study is not None
        return len(self.study.get_trials(deepcopy=False, states=(TrialState.PRUNED,)))

    def nothing_to_run(self) -> bool:
        """The trial count is reached, or a grid has run every point (no Ray is started)."""
        if self.counted() >= self.n_trials:
            return True
        assert self.study is not None
        # before the engine starts, RUNNING trials are a killed driver's: they will re-run
        self.stopped = grid_done(self.study, self.spec, live_running=False)
        return self.stopped is not None

    def best_trial(self) -> FrozenTrial | None:
        assert self.study is not None
        complete = self.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        return min(complete, key=lambda t: t.value) if complete else None  # type: ignore[arg-type,return-value]

    # ---------------------------------------------------------------- resume

    def recover(self) -> int:
        """Fail and re-enqueue trials a killed driver left RUNNING; close stale runs."""
        study, storage, client = self.study, self.ctx.storage, self.ctx.client
        assert study is not None
        recovered = 0
        study_id = storage.get_study_id_from_name(study.study_name)
        for t in study.get_trials(deepcopy=False):
            run_id = t.user_attrs.get("mlflow_run_id")
            if t.state == TrialState.RUNNING:
                trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, t.number)
                storage.set_trial_user_attr(trial_id, "interrupted", True)
                tell(study, t.number, state=TrialState.FAIL)
                study.enqueue_trial(t.params, user_attrs={"retry_of": t.number})
                if run_id:
                    close_interrupted_run(client, self.experiment.id, run_id)
                recovered += 1
            elif run_id and t.state in (TrialState.COMPLETE, TrialState.FAIL):
                run = client.get_run(run_id)
                if run.info.status == "RUNNING":  # killed between tell and closing the run
                    close_trial_run(client, run_id, self.spec, t)
        self.jobs.clear()
        return recovered

    # --------------------------------------------------------------- launch

    def next_units(self) -> list[Unit]:
        if self.t0 is None:
            self.t0 = time.perf_counter()
        if self.spec.parallel.population:
            return self._next_program()
        for running in self.jobs.values():  # the next seed wave of a trial whose wave ended
            done = len(running.results)
            if running.pruned_at is None and done == running.launched < len(running.units):
                return self._next_wave(running)
        full = len(self.jobs) >= self.spec.parallel.trials_in_flight
        if self.stopped is not None or full or self.counted() + len(self.jobs) >= self.n_trials:
            return []
        job = self.launch()
        if job is None:
            print(f"study {self.spec.name!r} stops: {self.stopped}", file=sys.stderr)
            return []
        self.jobs[job.trial.number] = job
        return self._next_wave(job)

    @staticmethod
    def _next_wave(job: TrialJob) -> list[Unit]:
        """Hand the trial's next seed wave to the engine."""
        start = job.launched
        job.launched = next(c for c in _cumulative(job.waves) if c > start)
        return job.units[start : job.launched]

    def launch(self) -> TrialJob | None:
        """Ask for one trial, open its parent run and make its units (None: the study
        stops, and ``self.stopped`` says why)."""
        opened = self._ask_and_open()
        if opened is None:
            return None
        trial, run_id, run_params, agent, env = opened
        par = self.spec.parallel
        units = []
        waves = []
        for wave in _waves(self.spec.seed_list, par.seed_waves):
            waves.append(len(range(0, len(wave), par.seeds_per_task)))
            units += self._units(trial, run_id, run_params, agent, env, wave)
        return TrialJob(trial, run_id, units, waves=waves)

    def _ask_and_open(self) -> Opened | None:
        """Ask for one trial and open its parent run: the trial, its run id, the params as
        logged, its agent and environment configs (None: the study stops, and
        ``self.stopped`` says why)."""
        assert self.study is not None
        asked = ask_new(self.study, self.spec)
        if isinstance(asked, str):
            self.stopped = asked
            return None
        trial, params = asked
        spec, ctx = self.spec, self.ctx
        agent, env = spec.configs(params)
        if hasattr(agent, "hidden"):
            trial.set_user_attr("hidden", list(agent.hidden))
        run_id, run_params = open_trial_run(
            ctx.client,
            self.experiment.id,
            spec,
            trial.number,
            self.storage_shown,
            params,
            agent.to_dict(),
        )
        trial.set_user_attr("mlflow_run_id", run_id)
        return trial, run_id, run_params, agent, env

    # ------------------------------------------------------------ programs

    def _next_program(self) -> list[Unit]:
        """Ask up to ``trials_per_program`` trials (fewer at the end of the study) when
        there is room for them, and hand out their population units."""
        par = self.spec.parallel
        size = par.trials_per_program
        want = min(size, self.n_trials - self.counted() - len(self.jobs))
        if self.stopped is not None or want <= 0:
            return []
        if len(self.jobs) + want > max(par.trials_in_flight, size):
            return []
        if par.device == "cuda" and not self.jobs:
            check_gpus(1)  # before anything is asked: a GPU-less Ray would wait for ever
        opened: list[Opened] = []
        while len(opened) < want:
            one = self._ask_and_open()
            if one is None:
                print(f"study {self.spec.name!r} stops: {self.stopped}", file=sys.stderr)
                break
            opened.append(one)
        if not opened:
            return []
        if self.bounds is None:
            self.bounds = population_bounds(self.spec)
        tasks = [
            seed_tasks(
                self.spec,
                self.ctx,
                self.experiment,
                trial=trial.number,
                seeds=self.spec.seed_list,
                agent=agent.to_dict(),
                env=env.to_dict(),
                parent_run_id=run_id,
                run_params=run_params,
            )
            for trial, run_id, run_params, agent, env in opened
        ]
        numbers = tuple(trial.number for trial, *_ in opened)
        units: list[Unit] = [
            DeviceUnit(
                train_population,
                (PopulationTask(list(members), self.bounds, par.population_layout, par.device),),
                numbers,
                par.threads_per_task,
                num_gpus=1.0 if par.device == "cuda" else 0.0,
            )
            for members in zip(*tasks, strict=True)  # one unit per batch of seeds
        ]
        for trial, run_id, *_ in opened:
            job = TrialJob(trial, run_id, units, waves=[len(units)], launched=len(units))
            self.jobs[trial.number] = job
        return units

    def _units(
        self,
        trial: optuna.Trial,
        run_id: str,
        run_params: dict[str, str],
        agent: Any,
        env: Any,
        seeds: list[int],
    ) -> list[Unit]:
        """The seed tasks of one wave of a trial."""
        spec = self.spec
        every = spec.pruner.report_every if self._curves else None
        tasks = seed_tasks(
            spec,
            self.ctx,
            self.experiment,
            trial=trial.number,
            seeds=seeds,
            agent=agent.to_dict(),
            env=env.to_dict(),
            parent_run_id=run_id,
            run_params=run_params,
        )
        return [seed_unit(t, (trial.number,), spec.parallel.threads_per_task, every) for t in tasks]

    @property
    def _curves(self) -> bool:
        """Whether a pruner decides on the seed tasks' learning curves."""
        return self.spec.pruner.type in CURVE_PRUNERS

    # ---------------------------------------------------------------- prune

    def on_report(self, unit: Unit, report: Any) -> bool:
        """A seed task's losses so far: once every task of the trial has reported an
        episode count, score the trial there as a finished one is scored, report it to
        Optuna and prune it if the pruner says so (cancelling all its tasks). Without a
        curve pruner a report only moves the progress bar."""
        assert isinstance(report, CurveReport)
        (number,) = unit.trials
        job = self.jobs[number]
        index = mark_reported(job, unit, report)
        if not self._curves:
            return False
        job.rows.setdefault(index, []).extend(report.rows)
        if job.pruned_at is not None:
            return report.episodes < self.spec.episodes
        at = job.reports.setdefault(report.episodes, {})
        at[index] = report.seed_losses
        if len(at) < len(job.units):
            return False
        losses = {s: v for part in at.values() for s, v in part.items()}
        if len(losses) < len(self.spec.seed_list):  # a seed diverged: the trial will fail
            return False
        value = self._score(job.trial.number, [losses[s] for s in self.spec.seed_list]).value
        job.trial.report(value, step=report.episodes)
        # at the last report the trial is trained: pruning it would save nothing and lose it
        if report.episodes < self.spec.episodes and job.trial.should_prune():
            job.pruned_at = report.episodes
            job.trial.set_user_attr("pruned_at_episode", report.episodes)
            return True
        return False

    def to_cancel(self) -> list[Unit]:
        """The units of pruned trials that still train (one that has reported its last
        episode count is recording its seeds: it is let finish)."""
        last = self.spec.episodes
        return [
            u
            for job in self.jobs.values()
            if job.pruned_at is not None
            for i, u in enumerate(job.units)
            if job.reported.get(i, 0) < last
        ]

    def _score(self, number: int, seed_losses: list[float]) -> Any:
        b = self.spec.bootstrap
        return trial_loss(
            seed_losses,
            bootstrap_random_state(self.spec.sampler.seed, number),
            method=b.method,
            n_resamples=b.n_resamples,
            confidence=b.confidence,
        )

    # --------------------------------------------------------------- record

    def on_done(self, unit: Unit, outcome: Outcome) -> None:
        if unit.fn is train_population:
            self._program_done(unit, outcome)
            return
        (number,) = unit.trials  # a seed batch is part of one trial
        job = self.jobs[number]
        if outcome.cancelled and job.pruned_at is not None:
            if outcome.value is None:  # stopped while training: its curves as reported
                index = next(i for i, u in enumerate(job.units) if u is unit)
                record_partial(unit.args[0], job.rows.get(index, []))
            job.results.append(outcome.value or SeedTaskResult())
        elif outcome.error is not None:  # a task that crashed fails its trial, not the study
            job.error = outcome.reason
            job.results.append(SeedTaskResult())
        else:
            result: SeedTaskResult = outcome.value
            job.results.append(result)
            self.seeds_done += len(result.seed_losses) + len(result.diverged)
        if len(job.results) == job.launched and self.spec.pruner.type == "wilcoxon":
            self._report_wave(job)
        if len(job.results) == len(job.units) or (
            job.pruned_at is not None and len(job.results) == job.launched
        ):
            self.complete(job)
            del self.jobs[number]

    def _program_done(self, unit: Unit, outcome: Outcome) -> None:
        """A population unit ended: each member's seeds go to its trial (a unit that
        failed fails every trial it carries), and a trial whose units are all back is
        told."""
        values = outcome.value
        if outcome.error is None and (values is None or len(values) != len(unit.trials)):
            got = "nothing" if values is None else f"{len(values)} results"
            outcome = Outcome(error=RuntimeError(f"{got} for {len(unit.trials)} trials"))
        for index, number in enumerate(unit.trials):
            job = self.jobs[number]
            if outcome.error is not None:
                job.error = outcome.reason
                job.results.append(SeedTaskResult())
            else:
                result: SeedTaskResult = outcome.value[index]
                job.results.append(result)
                self.seeds_done += len(result.seed_losses) + len(result.diverged)
            if len(job.results) == len(job.units):
                self.complete(job)
                del self.jobs[number]

    def _report_wave(self, job: TrialJob) -> None:
        """A seed wave ended: report each of its seeds' losses at step = the seed's index
        (Optuna's WilcoxonPruner pairs them with the best trial's), and prune the trial
        there if the pruner says so (its later waves then never start)."""
        if job.error is not None:
            return
        losses: dict[int, float] = {}
        for r in job.results:
            losses.update(r.seed_losses)
        for index, seed in enumerate(self.spec.seed_list):
            if seed in losses and index not in job.seeds_reported:
                job.trial.report(losses[seed], step=index)
                job.seeds_reported.add(index)
        if job.launched < len(job.units) and job.trial.should_prune():
            job.pruned_at = len(losses)
            job.trial.set_user_attr("pruned_at_seeds", len(losses))

    def complete(self, job: TrialJob) -> float | None:
        """Tell the trial's result; a trial no longer RUNNING (another driver failed it) is
        logged and skipped, never a crash."""
        assert self.study is not None
        try:
            current = self.study.get_trials(deepcopy=False)[job.trial.number].state
            if current != TrialState.RUNNING:
                raise UpdateFinishedTrialError(f"it is {current.name}")
            return self._tell_result(job)
        except UpdateFinishedTrialError as exc:
            print(
                f"warning: trial {job.trial.number} of study {self.spec.name!r} was finished "
                f"elsewhere ({str(exc).splitlines()[0] if str(exc) else 'finished'}); "
                "its result is not recorded",
                file=sys.stderr,
            )
            return None

    def _tell_result(self, job: TrialJob) -> float | None:
        trial, spec, study = job.trial, self.spec, self.study
        assert study is not None
        if job.pruned_at is not None:  # told with the value it was pruned at
            frozen = tell(study, trial, state=TrialState.PRUNED)
            client = self.ctx.client
            query = f"tags.`{TAG_PARENT}` = '{job.run_id}'"
            for child in client.search_runs([self.experiment.id], query):  # finished ones too
                client.set_tag(child.info.run_id, TAG_PRUNED, "true")
            close_trial_run(client, job.run_id, spec, frozen)
            return None
        seed_losses: dict[int, float] = {}
        diverged: dict[int, int] = {}
        for r in job.results:
            seed_losses.update(r.seed_losses)
            diverged.update(r.diverged)
        trial.set_user_attr("seed_losses", {str(k): v for k, v in sorted(seed_losses.items())})
        reason = job.error
        if reason is None and diverged:
            reason = "diverged: " + ", ".join(
                f"seed {s} at episode {e}" for s, e in sorted(diverged.items())
            )
        if reason is not None:
            trial.set_user_attr("fail_reason", reason)
            frozen = tell(study, trial, state=TrialState.FAIL)
            close_trial_run(self.ctx.client, job.run_id, spec, frozen)
            return None
        loss = self._score(trial.number, [seed_losses[s] for s in spec.seed_list])
        for key, value in dataclasses.asdict(loss).items():
            trial.set_user_attr(f"loss_{key}", value)
        frozen = tell(study, trial, values=loss.value)
        close_trial_run(self.ctx.client, job.run_id, spec, frozen)
        return loss.value

    # ------------------------------------------------------------- progress

    def progress(self) -> Progress:
        best = self.best_trial()
        elapsed = max(time.perf_counter() - (self.t0 or time.perf_counter()), 1e-9)
        return Progress(
            "sweep",
            self.counted(),
            self.n_trials,
            unit="trial",
            details={
                "running": str(len(self.jobs)),
                **training_detail(self.jobs, self.spec.episodes),
                **({"pruned": str(self.pruned())} if self.spec.pruner.active else {}),
                "best": "-" if best is None or best.value is None else f"{best.value:.3f}",
                "seeds_per_s": f"{self.seeds_done / elapsed:.2f}",
            },
        )

    def summary(self) -> SweepSummary:
        best = self.best_trial()
        return SweepSummary(
            self.spec.name,
            self.storage_shown,
            mask_url(self.ctx.tracking_uri),
            self.experiment.id,
            self.counted(),
            None if best is None else best.value,
            {} if best is None else dict(best.params),
            self.stopped,
            self.pruned(),
            self.failed(),
        )


def _waves(seeds: list[int], waves: int) -> list[list[int]]:
    """``seeds`` in ``waves`` consecutive groups, as equal as they come (earlier larger)."""
    size, extra = divmod(len(seeds), waves)
    out, start = [], 0
    for w in range(waves):
        end = start + size + (1 if w < extra else 0)
        out.append(seeds[start:end])
        start = end
    return [w for w in out if w]


def _cumulative(sizes: list[int]) -> list[int]:
    total, out = 0, []
    for size in sizes:
        total += size
        out.append(total)
    return out


__all__ = ["OptunaKind", "SweepSummary", "TrialJob"]
