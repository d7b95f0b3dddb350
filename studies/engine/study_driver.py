"""The engine over one TPE or grid study: what ``lander sweep`` runs for such a spec."""

from __future__ import annotations

from studies.engine.loop import Engine, SweepOptions
from studies.kind import ProgressFn
from studies.kinds.optuna_trials import OptunaKind, SweepSummary, TrialJob
from studies.spec import StudySpec


class StudyDriver(Engine):
    """Runs one study to its trial count (:class:`~studies.kinds.optuna_trials.OptunaKind`
    on the :class:`~studies.engine.loop.Engine`). Creating it opens the stores and checks
    the study (a changed spec, another driver), before Ray starts."""

    def __init__(self, spec: StudySpec, options: SweepOptions) -> None:
        self.trials = OptunaKind(spec, options.n_trials)
        super().__init__(self.trials, options)

    def _launch(self) -> TrialJob | None:
        """Launch one trial's units outside the loop (a test tells its result itself)."""
        job = self.trials.launch()
        if job is not None:
            job.refs = [self.submit(unit) for unit in job.units]
        return job

    def _complete(self, job: TrialJob) -> float | None:
        return self.trials.complete(job)


def run_sweep(
    spec: StudySpec, options: SweepOptions, progress: ProgressFn | None = None
) -> SweepSummary:
    """Run (or resume) a study to its trial count and return where its results are."""
    summary: SweepSummary = StudyDriver(spec, options).run(progress)
    return summary


__all__ = ["StudyDriver", "run_sweep"]
