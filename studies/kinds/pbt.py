"""The population-based-training study kind: Ray Tune's PBT or PB2 over DQN members.

One study kind of the engine (issue #18), an :class:`~studies.kind.ExternalKind`: Ray Tune
owns the trial loop, the scheduling of the population, its checkpoints and
``Tuner.restore``; the engine owns the spec, the stores, the MLflow experiment, the lease,
Ray (local or ``--ray-address``), signals and progress, as for every study.

- Each member is one Tune trial training the spec's seeds in one batched DQN trainer
  (:mod:`studies.kinds.pbt_tune`), reporting every ``interval_episodes`` the TPE loss on
  its curves so far; Tune's synchronous PBT (or PB2) clones the top ``quantile`` of
  members into the bottom one and perturbs their hyperparameters.
- Tune keeps its experiment under ``ROOT/tune/<study>`` (an absolute path); its console
  output is off and the CLI's progress bar is on.
- An Optuna study of the same name, without trials, holds the driver lease and the spec's
  fingerprint, so that a second driver and a changed spec are refused as for TPE.
- A rerun of the same command after a killed or stopped driver restores the Tune
  experiment: finished members stay finished, the others go on from their last
  checkpoints, and the perturbations stay synchronous and draw what they would have
  drawn (the same population makes the same moves, interrupted or not). A stopped driver closes the
  unfinished members' parent runs as KILLED; the next start reopens them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from lander.vocabulary import (
    CLONED_FROM_METRIC,
    LOSS,
    PARAM_PREFIX,
    TAG_FAIL_REASON,
    TAG_LINEAGE,
    TAG_TRIAL,
    TUNE_FOLDER,
)
from studies.engine.signals import stop_signals_as_sigint
from studies.errors import StudyError
from studies.kind import ExternalKind, ProgressFn
from studies.kinds.optuna_study import check_demonstrations, load_study
from studies.kinds.pbt_runs import (
    DONE,
    fail_member_run,
    member_runs,
    pause_member_runs,
    prepare_member_runs,
)
from studies.pbt_space import TuneSpace
from studies.spec import StudySpec
from studies.stores import mask_url

if TYPE_CHECKING:
    from studies.engine.context import Context


@dataclass
class PBTSummary:
    """What a population study found and where it is stored."""

    study_name: str
    storage: str
    tracking_uri: str
    experiment_id: str
    tune_path: str
    population: int
    finished: int
    failed: int
    best_member: int | None
    best_value: float | None
    best_params: dict[str, str]
    best_lineage: str


class PBTKind(ExternalKind):
    """A ``pbt`` study (see the module docstring)."""

    uses_storage = True

    def __init__(self, spec: StudySpec) -> None:
        assert spec.pbt is not None
        self.spec = spec
        self.name = spec.name
        self.tag = "pbt"
        self.storage_url = spec.storage
        self.tracking_uri = spec.tracking_uri
        self.space = TuneSpace.of(spec.search_space, spec.pbt.scheduler)
        self.running = False
        self.parent_runs: dict[int, str] = {}

    def check(self) -> None:
        check_demonstrations(self.spec)

    def open(self, ctx: Context) -> None:
        assert ctx.storage_url is not None
        self.ctx = ctx
        self.study = load_study(self.spec, ctx.storage, ctx.storage_url)
        self.experiment = ctx.experiment()
        self.tune_path = ctx.root.absolute() / TUNE_FOLDER / self.spec.name

    def _runs(self) -> dict[int, Any]:
        return member_runs(self.ctx.client, self.experiment.id, self.spec)

    def recorded(self) -> int:
        """Members with a parent run: an earlier driver started them (0: a new population)."""
        return len(self._runs())

    def unfinished(self) -> int:
        """Members whose parent run has not ended."""
        assert self.spec.pbt is not None
        runs = self._runs()
        return sum(
            runs.get(m) is None or runs[m].info.status not in DONE
            for m in range(self.spec.pbt.population)
        )

    def nothing_to_run(self) -> bool:
        return self.unfinished() == 0

    def recover(self) -> int:
        """At the start: make every member's parent run (closing those a killed driver
        left half recorded). After a stop: no member trains any more (the engine ends Ray
        next); returns how many members are unfinished, to go on at the next run."""
        if self.running:
            pause_member_runs(self.ctx.client, self.parent_runs)
            return self.unfinished()
        self.parent_runs, restarted = prepare_member_runs(
            self.ctx.client, self.experiment.id, self.spec
        )
        return restarted

    def run(self, ctx: Context, progress: ProgressFn | None) -> None:
        from studies.kinds.pbt_tune import MemberFailed, MemberPlan, Watch, make_tuner, quiet_tune

        assert self.study is not None
        plan = MemberPlan(
            self.spec,
            self.space,
            ctx.tracking_uri,
            self.experiment.id,
            self.experiment.scheme,
            self.parent_runs,
        )
        self.running = True
        try:
            watch = Watch(progress, self._clones())
            with quiet_tune(self.spec.name, watch), stop_signals_as_sigint():
                make_tuner(plan, self.tune_path).fit()
        except MemberFailed as failed:
            run = ctx.client.get_run(self.parent_runs[failed.member])
            if run.info.status not in DONE:  # it died before it could say why
                fail_member_run(ctx.client, run.info.run_id, "its Ray actor died")
            reason = ctx.client.get_run(run.info.run_id).data.tags.get(TAG_FAIL_REASON, "")
            raise StudyError(
                f"population {self.spec.name!r}: member {failed.member} failed ({reason}); "
                "the others keep their checkpoints: run the same command to go on without it"
            ) from None
        if self.unfinished():  # Tune stopped before the end: Ctrl-C (its own handler)
            raise KeyboardInterrupt

    def _clones(self) -> set[tuple[int, int]]:
        """The clones earlier drivers recorded, as ``(member, episodes)``."""
        return {
            (member, m.step)
            for member, run_id in self.parent_runs.items()
            for m in self.ctx.client.get_metric_history(run_id, CLONED_FROM_METRIC)
        }

    def summary(self) -> PBTSummary:
        assert self.spec.pbt is not None
        runs = list(self._runs().values())
        finished = [r for r in runs if r.info.status == "FINISHED" and LOSS in r.data.metrics]
        best = min(finished, key=lambda r: r.data.metrics[LOSS], default=None)
        params = {}
        if best is not None:
            params = {
                k.removeprefix(PARAM_PREFIX): v
                for k, v in best.data.params.items()
                if k.startswith(PARAM_PREFIX)
            }
        return PBTSummary(
            self.spec.name,
            mask_url(self.ctx.storage_url or ""),
            mask_url(self.ctx.tracking_uri),
            self.experiment.id,
            str(self.tune_path),
            self.spec.pbt.population,
            len(finished),
            sum(r.info.status == "FAILED" for r in runs),
            None if best is None else int(best.data.tags[TAG_TRIAL]),
            None if best is None else float(best.data.metrics[LOSS]),
            params,
            "-" if best is None else best.data.tags.get(TAG_LINEAGE, "-"),
        )


__all__ = ["PBTKind", "PBTSummary"]
