"""The held-out validation kind: a study's best trials trained again on fresh seeds.

Its units are a trial's: one :func:`studies.worker.train_seed_batch` per
``seeds_per_task`` held-out seeds (batched as in the study, ``[parallel]`` of its spec),
``trials_in_flight`` validations at a time, on a local Ray or a cluster. Each validated
trial gets an MLflow parent run in the study's experiment (kind ``validation``, tagged with
its key, trial number and tuning rank, linked to the trial's run) under which the worker
logs the seed runs as it logs a trial's; the seed runs are then tagged with the key too.
Their parent is no trial run, so export, report and Pareto never count them as a trial's.

When every batch is back, the seed losses are reduced as the study reduces a trial's
(:func:`studies.validation.heldout_loss`) and recorded on the parent run, which ends
FINISHED; a seed that diverged makes the validation's result "diverged" (FINISHED, state
FAIL, kept: it would diverge again), a task that crashed ends it FAILED (trained again by
a rerun). A rerun of the same command skips every trial with a FINISHED validation of the
same key; a validation a killed or stopped driver left RUNNING is closed as KILLED and
tagged interrupted (with its seed runs), and trained again. The engine holds the study's
driver lease meanwhile, so a sweep of the study and a second validation wait.

At the end :meth:`ValidationKind.summary` records the table on a summary run (kind
``validation-summary``, one per key and K; rewritten only when the table changed).
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mlflow.entities import Metric, Param

from lander.vocabulary import (
    LOSS,
    PARAM_PREFIX,
    RUN_VALIDATION,
    RUN_VALIDATION_SUMMARY,
    SEED_LOSS_PREFIX,
    TAG_FAIL_REASON,
    TAG_KIND,
    TAG_PARENT,
    TAG_STATE,
    TAG_STUDY,
    TAG_TOP_K,
    TAG_TRIAL,
    TAG_TUNING_RANK,
    TAG_VALIDATED_RUN,
    TAG_VALIDATION,
    TUNING_PREFIX,
    VALIDATION_ROWS_FILE,
    VALIDATION_TABLE_FILE,
)
from studies.errors import StudyError
from studies.kind import Outcome, Progress, Unit, UnitKind
from studies.kinds.seed_tasks import mark_reported, seed_tasks, seed_unit, training_detail
from studies.kinds.trial_runs import PARAM_LIMIT, close_interrupted_run
from studies.run_context import run_tags
from studies.validation import (
    ValidationPlan,
    ValidationTable,
    Winner,
    heldout_loss,
    rank_heldout,
    read_table,
    search_all,
    seeds_text,
    table_markdown,
    validation_row,
    validation_runs,
)
from studies.worker import SeedTaskResult

if TYPE_CHECKING:
    from studies.engine.context import Context


@dataclass
class ValidationJob:
    """A validation in flight: its parent run, its units and what came back of them."""

    winner: Winner
    run_id: str
    units: list[Unit]
    results: list[SeedTaskResult] = field(default_factory=list)
    error: str | None = None
    reported: dict[int, int] = field(default_factory=dict)
    """Unit index -> the last episode count it reported (the progress bar's)."""


@dataclass(frozen=True)
class ValidationSummary:
    """What a validation found and where it is stored."""

    table: ValidationTable
    markdown: str
    experiment_id: str
    summary_run: str
    trained: int
    """Validations this driver trained (0: every one was recorded already)."""
    failed: int
    """Validations whose task crashed (a rerun trains them again)."""


class ValidationKind(UnitKind):
    """Validates a study's K best trials on held-out seeds (see the module docstring)."""

    uses_storage = True

    def __init__(self, plan: ValidationPlan) -> None:
        self.plan = plan
        self.name = plan.study
        self.tag = plan.spec.kind
        self.storage_url = plan.storage
        self.tracking_uri = plan.tracking_uri
        self.jobs: dict[int, ValidationJob] = {}
        """Validations in flight, by trial number."""
        self.pending: list[Winner] = []
        self.finished = 0
        self.trained = 0
        self.failed = 0
        self.seeds_done = 0
        self.t0: float | None = None

    def open(self, ctx: Context) -> None:
        import optuna

        self.ctx = ctx
        found = ctx.existing_experiment()
        if found is None:  # the plan found it; a store changed under us
            raise StudyError(f"study {self.name!r} has no MLflow experiment")
        self.experiment = found
        # The engine holds this study's lease while the validation runs.
        self.study = optuna.load_study(study_name=self.name, storage=ctx.storage)

    # ---------------------------------------------------------------- resume

    def _runs(self) -> dict[int, Any]:
        return validation_runs(self.ctx.client, self.experiment.id, self.name, self.plan.key)

    def recover(self) -> int:
        """Close validations a killed or stopped driver left RUNNING; list what is left."""
        client = self.ctx.client
        query = (
            f"tags.`{TAG_KIND}` = '{RUN_VALIDATION}' and tags.`{TAG_STUDY}` = '{self.name}' "
            "and attributes.status = 'RUNNING'"
        )
        stale = search_all(client, self.experiment.id, query)
        for run in stale:  # the lease says no other driver runs them
            close_interrupted_run(client, self.experiment.id, run.info.run_id)
        self.jobs.clear()
        runs = self._runs()
        done = {n for n, r in runs.items() if r.info.status == "FINISHED"}
        self.pending = [w for w in self.plan.winners if w.number not in done]
        self.finished = self.plan.top_k - len(self.pending)
        return len(stale)

    def nothing_to_run(self) -> bool:
        return not self.pending

    # --------------------------------------------------------------- launch

    def next_units(self) -> list[Unit]:
        if self.t0 is None:
            self.t0 = time.perf_counter()
        if not self.pending or len(self.jobs) >= self.plan.spec.parallel.trials_in_flight:
            return []
        job = self.launch(self.pending.pop(0))
        self.jobs[job.winner.number] = job
        return job.units

    def launch(self, w: Winner) -> ValidationJob:
        """Open winner ``w``'s validation parent run and make its seed-batch units."""
        plan, spec, ctx = self.plan, self.plan.spec, self.ctx
        run_id, run_params = self._open_run(w)
        tasks = seed_tasks(
            spec,
            ctx,
            self.experiment,
            trial=w.number,
            seeds=list(plan.seeds),
            agent=w.agent,
            env=w.env,
            parent_run_id=run_id,
            run_params=run_params,
            episodes=plan.episodes,
            test_episodes=plan.test_episodes,
        )
        threads = spec.parallel.threads_per_task
        return ValidationJob(w, run_id, [seed_unit(task, (w.number,), threads) for task in tasks])

    def _open_run(self, w: Winner) -> tuple[str, dict[str, str]]:
        plan, client = self.plan, self.ctx.client
        run = client.create_run(
            self.experiment.id,
            run_name=f"validation-trial-{w.number}-seeds-{seeds_text(plan.seeds)}",
            tags={
                **run_tags(),
                TAG_STUDY: plan.study,
                TAG_TRIAL: str(w.number),
                TAG_KIND: RUN_VALIDATION,
                TAG_VALIDATION: plan.key,
                TAG_VALIDATED_RUN: w.run_id,
                TAG_TUNING_RANK: str(w.rank),
            },
        )
        run_id = str(run.info.run_id)
        logged = {
            **{f"{PARAM_PREFIX}{k}": v for k, v in w.params.items()},
            **{f"agent.{k}": v for k, v in w.agent.items()},
            "env.scenario": plan.spec.scenario,
            "episodes": plan.episodes,
            "test_episodes": plan.test_episodes,
            "seeds": list(plan.seeds),
            "tuning_seeds": list(plan.tuning_seeds),
            "loss": plan.spec.loss,
        }
        run_params = {k: str(v)[:PARAM_LIMIT] for k, v in logged.items()}
        client.log_batch(run_id, params=[Param(k, v) for k, v in run_params.items()])
        ts = int(time.time() * 1000)
        tuning = {"": w.loss, "_mean": w.mean, "_ci_low": w.ci_low, "_ci_high": w.ci_high}
        client.log_batch(
            run_id,
            metrics=[Metric(f"{TUNING_PREFIX}{LOSS}{k}", v, ts, 0) for k, v in tuning.items()],
        )
        return run_id, run_params

    # --------------------------------------------------------------- record

    def on_done(self, unit: Unit, outcome: Outcome) -> None:
        (number,) = unit.trials  # a seed batch is part of one validation
        assert isinstance(number, int)
        job = self.jobs[number]
        if outcome.error is not None or outcome.cancelled:
            job.error = outcome.reason or "cancelled"
            job.results.append(SeedTaskResult())
        else:
            result: SeedTaskResult = outcome.value
            job.results.append(result)
            self.seeds_done += len(result.seed_losses) + len(result.diverged)
        if len(job.results) == len(job.units):
            self.complete(job)
            del self.jobs[number]

    def complete(self, job: ValidationJob) -> None:
        """Score a validation whose every batch is back and close its parent run."""
        client, run_id = self.ctx.client, job.run_id
        seed_losses: dict[int, float] = {}
        diverged: dict[int, int] = {}
        for r in job.results:
            seed_losses.update(r.seed_losses)
            diverged.update(r.diverged)
        children = client.search_runs([self.experiment.id], f"tags.`{TAG_PARENT}` = '{run_id}'")
        for child in children:
            client.set_tag(child.info.run_id, TAG_VALIDATION, self.plan.key)
        ts = int(time.time() * 1000)
        metrics = [
            Metric(f"{SEED_LOSS_PREFIX}{s}", v, ts, 0) for s, v in sorted(seed_losses.items())
        ]
        self.trained += 1
        if job.error is None and not diverged:
            loss = heldout_loss(self.plan.spec, job.winner.number, seed_losses)
            metrics += [Metric(LOSS, loss.value, ts, 0)]
            metrics += [
                Metric(f"{LOSS}_{k}", getattr(loss, k), ts, 0)
                for k in ("mean", "ci_low", "ci_high")
            ]
            state, status = "COMPLETE", "FINISHED"
        else:
            reason = job.error or "diverged: " + ", ".join(
                f"seed {s} at episode {e}" for s, e in sorted(diverged.items())
            )
            client.set_tag(run_id, TAG_FAIL_REASON, reason[:5000])
            state, status = "FAIL", "FAILED" if job.error else "FINISHED"
        if metrics:
            client.log_batch(run_id, metrics=metrics)
        client.set_tag(run_id, TAG_STATE, state)
        client.set_terminated(run_id, status)
        if status == "FINISHED":
            self.finished += 1
        else:
            self.failed += 1

    # ------------------------------------------------------------- progress

    def on_report(self, unit: Unit, report: Any) -> bool:
        """A seed unit's progress: how many episodes its seeds have trained."""
        (number,) = unit.trials
        assert isinstance(number, int)
        mark_reported(self.jobs[number], unit, report)
        return False

    def progress(self) -> Progress:
        elapsed = max(time.perf_counter() - (self.t0 or time.perf_counter()), 1e-9)
        details = {"running": str(len(self.jobs)), **training_detail(self.jobs, self.plan.episodes)}
        details["seeds_per_s"] = f"{self.seeds_done / elapsed:.2f}"
        if self.failed:
            details["failed"] = str(self.failed)
        return Progress(
            "validate",
            self.finished + self.failed,
            self.plan.top_k,
            unit="trial",
            label="validation",
            details=details,
        )

    def table(self) -> ValidationTable:
        """The table of the plan's trials as the stored validation runs hold them now."""
        plan, b = self.plan, self.plan.spec.bootstrap
        runs = self._runs()
        rows = rank_heldout([validation_row(w, runs.get(w.number)) for w in plan.winners])
        return ValidationTable(
            plan.study,
            plan.key,
            plan.seeds,
            plan.tuning_seeds,
            plan.episodes,
            plan.test_episodes,
            plan.spec.loss,
            b.method,
            b.confidence,
            rows,
        )

    def summary(self) -> ValidationSummary:
        """The table, recorded on the key's summary run (rewritten only if it changed)."""
        table = self.table()
        markdown = table_markdown(table)
        run_id = self._record(table, markdown)
        return ValidationSummary(
            dataclasses.replace(table, run_id=run_id),
            markdown,
            self.experiment.id,
            run_id,
            self.trained,
            self.failed,
        )

    def _record(self, table: ValidationTable, markdown: str) -> str:
        client, plan = self.ctx.client, self.plan
        query = (
            f"tags.`{TAG_KIND}` = '{RUN_VALIDATION_SUMMARY}' and tags.`{TAG_STUDY}` = "
            f"'{plan.study}' and tags.`{TAG_VALIDATION}` = '{plan.key}' and "
            f"tags.`{TAG_TOP_K}` = '{plan.top_k}'"
        )
        found = search_all(client, self.experiment.id, query)
        if found:
            run = found[0]
            stored = read_table(client, run)
            if stored is not None and stored.to_json() == table.to_json():
                return str(run.info.run_id)
            run_id = str(run.info.run_id)
        else:
            run_id = str(
                client.create_run(
                    self.experiment.id,
                    run_name=f"validation-top{plan.top_k}-seeds-{seeds_text(plan.seeds)}",
                    tags={
                        **run_tags(),
                        TAG_STUDY: plan.study,
                        TAG_KIND: RUN_VALIDATION_SUMMARY,
                        TAG_VALIDATION: plan.key,
                        TAG_TOP_K: str(plan.top_k),
                    },
                ).info.run_id
            )
        with tempfile.TemporaryDirectory() as tmp:
            for name, text in (
                (VALIDATION_TABLE_FILE, markdown),
                (VALIDATION_ROWS_FILE, table.to_json()),
            ):
                (Path(tmp) / name).write_text(text)
                client.log_artifact(run_id, str(Path(tmp) / name))
        client.set_terminated(run_id, "FINISHED")
        return run_id


__all__ = ["ValidationJob", "ValidationKind", "ValidationSummary"]
