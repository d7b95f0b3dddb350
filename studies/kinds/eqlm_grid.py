"""The EQLM grid as a study kind: pretraining runs first, then batches of cells.

Its units: one :func:`~studies.kinds.eqlm_tasks.pretrain_task` for every pretraining run
still missing (a streaming unit: its episode counts are the ``pretrain`` progress), then,
per pretraining run, its missing cells in batches of ``cells_per_task``
(:func:`~studies.kinds.eqlm_tasks.cells_task`; one unit holds several cells). Resuming
reads what finished from the experiment: finished pretraining runs and cells are kept,
and the init runs (one per pretraining run and initialisation) are made once. The cells
of a grid and their order of batching are the same on every run, so a resumed grid
computes what its first run would have.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from lander.vocabulary import (
    RUN_CELL,
    RUN_INIT,
    RUN_PRETRAIN,
    TAG_INIT,
    TAG_KIND,
    TAG_PARENT,
    TAG_PRETRAIN,
    TAG_SEED,
)
from studies.eqlm_grid import GridSpec, check_refine
from studies.errors import StudyError
from studies.kind import Outcome, Progress, Unit, UnitKind
from studies.kinds.eqlm_seeds import GridSeeds
from studies.kinds.eqlm_tasks import cells_task, pretrain_task
from studies.run_context import run_tags

if TYPE_CHECKING:
    from studies.engine.context import Context

Cell = tuple[int, int, int]
"""(pretrain, init, seed)."""


def finished_runs(client: Any, experiment_id: str, kind: str) -> list[Any]:
    """The experiment's FINISHED runs of one kind (``pretrain``, ``cell``, ...)."""
    found = client.search_runs([experiment_id], f"tags.`{TAG_KIND}` = '{kind}'", max_results=50_000)
    return [r for r in found if r.info.status == "FINISHED"]


class GridKind(UnitKind):
    """An ``eqlm-grid`` spec (see the module docstring)."""

    tag = "eqlm-grid"

    def __init__(
        self, spec: GridSpec, refine: tuple[int, int] | None = None, extra_seeds: int = 32
    ) -> None:
        self.spec = spec
        self.name = spec.name
        self.tracking_uri = spec.tracking_uri
        self.refine = refine
        self.extra_seeds = extra_seeds
        self.pretraining = False
        self.cells_launched = False
        self.episodes = 0
        self.ran = 0

    def check(self) -> None:
        check_refine(self.spec, self.refine, self.extra_seeds)
        from agents.config import get_preset

        pre = self.spec.pretrain
        if pre.demos is not None:
            from lander.config import make_config
            from lander.demo_file import DemoFileError, load_for

            try:
                load_for(pre.demos, make_config(pre.scenario, **pre.env_overrides))
            except DemoFileError as exc:
                raise StudyError(f"pretrain.demos = {pre.demos!r}: {exc}") from None
        k_demo = get_preset(pre.preset, **pre.overrides).k_demo
        if pre.demos is None and k_demo > 0:
            raise StudyError(
                f"pretrain: k_demo = {k_demo} (preset {pre.preset!r}) draws from a "
                "demonstration file; allowed: set pretrain.demos = FILE, or k_demo = 0 in "
                "pretrain.overrides"
            )

    def open(self, ctx: Context) -> None:
        s, client = self.spec, ctx.client
        self.ctx = ctx
        self.experiment = ctx.experiment()
        self.seeds = GridSeeds(self.experiment.scheme)
        eid = self.experiment.id
        self.pre_ids = {
            int(r.data.tags[TAG_PRETRAIN]): r.info.run_id
            for r in finished_runs(client, eid, RUN_PRETRAIN)
        }
        self.missing = [p for p in range(s.pretrain.runs) if p not in self.pre_ids]
        self.init_ids = {
            (int(r.data.tags[TAG_PRETRAIN]), int(r.data.tags[TAG_INIT])): r.info.run_id
            for r in client.search_runs(
                [eid], f"tags.`{TAG_KIND}` = '{RUN_INIT}'", max_results=50_000
            )
        }
        self.done = {
            (int(r.data.tags[TAG_PRETRAIN]), int(r.data.tags[TAG_INIT]), int(r.data.tags[TAG_SEED]))
            for r in finished_runs(client, eid, RUN_CELL)
        }
        self.wanted: set[Cell] = {
            (p, i, k)
            for p in range(s.pretrain.runs)
            for i in range(s.inits)
            for k in range(s.seeds)
        }
        if self.refine is not None:
            extra = range(s.seeds, s.seeds + self.extra_seeds)
            self.wanted |= {(*self.refine, k) for k in extra}

    def nothing_to_run(self) -> bool:
        pairs = {(p, i) for p in range(self.spec.pretrain.runs) for i in range(self.spec.inits)}
        return not self.missing and self.wanted <= self.done and pairs <= set(self.init_ids)

    # --------------------------------------------------------------- units

    def next_units(self) -> list[Unit]:
        data, ctx = self.spec.model_dump(), self.ctx
        if self.missing:
            if self.pretraining:
                return []
            self.pretraining = True
            pretrain = (data, self.missing, ctx.tracking_uri, self.experiment.id)
            trials = tuple((RUN_PRETRAIN, p) for p in self.missing)
            return [Unit(pretrain_task, pretrain, trials, self.spec.threads_per_task)]
        if self.cells_launched:
            return []
        self.cells_launched = True
        self._make_init_runs()
        units = []
        for p in range(self.spec.pretrain.runs):
            todo = [c for c in sorted(self.wanted) if c[0] == p and c not in self.done]
            for start in range(0, len(todo), self.spec.cells_per_task):
                batch = todo[start : start + self.spec.cells_per_task]
                cells = [
                    (i, k, self.init_ids[(p, i)], self.seeds.cell(p, i, k)) for _, i, k in batch
                ]
                args = (
                    data,
                    p,
                    self.pre_ids[p],
                    self.seeds.replay_sample(p),
                    cells,
                    ctx.tracking_uri,
                    self.experiment.id,
                    self.experiment.scheme,
                )
                units.append(Unit(cells_task, args, tuple(batch), self.spec.threads_per_task))
        return units

    def _make_init_runs(self) -> None:
        client = self.ctx.client
        for p in range(self.spec.pretrain.runs):
            for i in range(self.spec.inits):
                if (p, i) in self.init_ids:
                    continue
                run = client.create_run(
                    self.experiment.id,
                    run_name=f"init-{p}-{i}",
                    tags={
                        **run_tags(),
                        TAG_KIND: RUN_INIT,
                        TAG_PRETRAIN: str(p),
                        TAG_INIT: str(i),
                        TAG_PARENT: self.pre_ids[p],
                    },
                )
                client.set_terminated(run.info.run_id, "FINISHED")
                self.init_ids[(p, i)] = run.info.run_id

    def on_report(self, unit: Unit, report: Any) -> bool:
        self.episodes = int(report)  # the pretraining task's episodes so far
        return False

    def on_done(self, unit: Unit, outcome: Outcome) -> None:
        if outcome.error is not None:  # a failed task fails the grid, as it always did
            raise outcome.error
        if unit.fn is pretrain_task:
            self.pre_ids.update(outcome.value)
            self.missing = []
            self.pretraining = False
        else:
            self.ran += int(outcome.value)

    # ------------------------------------------------------------ progress

    def progress(self) -> Progress:
        if self.missing:
            total = len(self.missing) * self.spec.pretrain.episodes
            return Progress("pretrain", self.episodes, total, "episode", "pretraining")
        done = len(self.done & self.wanted) + self.ran
        return Progress("cells", done, len(self.wanted), "cell", "cells")

    def summary(self) -> dict[str, Any]:
        total = len(finished_runs(self.ctx.client, self.experiment.id, RUN_CELL))
        return {
            "experiment_id": self.experiment.id,
            "cells_run": self.ran,
            "cells_finished": total,
            "pretrain_runs": len(self.pre_ids),
            "tracking_uri": self.ctx.tracking_uri,
        }


__all__ = ["GridKind", "finished_runs"]
