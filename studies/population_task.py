"""The unit of work of a population: several TPE or grid trials as one batched program.

With ``[parallel] trials_per_program`` > 1 (or a ``device`` other than the CPU) the Optuna
kind hands the engine :func:`train_population` instead of seed batches: one Ray task
trains every member (one trial each, described by the :class:`~studies.worker.SeedTask`
it would have had: its seeds, its parent run, its parameters) with
:class:`agents.population.PopulationTrainer`, then records each member exactly as a seed
task records its seeds (:func:`studies.worker.record_seeds`): the same seed child runs
under the trial's parent run, with the same parameters, metrics, tags and artifacts as
the trial trained alone. Like a seed task it never touches the Optuna storage.

A padded program pads every network to :func:`population_bounds`, the widest
configuration the *spec* allows (never the widest of the program's members), so that a
trial's numbers do not depend on which trials share its program. Members whose
environments differ (a searched ``env.`` field) train as one program per environment,
one after the other in the same task.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from agents.population_types import Layout, Member, PopulationBounds
from agents.registry import TrainOutput, kind_of
from agents.search_space import extreme_points
from lander.config import EnvConfig, stored_env
from lander.demo_file import load_demonstrations
from studies.worker import SeedTask, SeedTaskResult, record_seeds

if TYPE_CHECKING:
    from agents.dqn import TrainResult
    from studies.spec import StudySpec


@dataclass
class PopulationTask:
    """Everything a population task needs; plain data, so that it travels to any node."""

    members: list[SeedTask]
    """One per trial, in the order of the unit's trials (the same seeds and episodes)."""
    bounds: PopulationBounds
    """What a padded program pads to (:func:`population_bounds`)."""
    layout: Layout = "padded"
    device: str = "cpu"


@dataclass(frozen=True)
class _Trained:
    """A finished trainer as the agent kind's ``output`` reads one: its result."""

    held: TrainResult

    def result(self) -> TrainResult:
        return self.held


def train_population(task: PopulationTask) -> list[SeedTaskResult]:
    """Train the members as one program (one per environment), record each member's seeds
    as MLflow child runs of its trial, and return each member's seed losses, in order."""
    import torch

    from agents.population import PopulationTrainer

    t0 = time.perf_counter()
    first = task.members[0]
    torch.set_num_threads(first.threads)
    kind = kind_of(first.preset)
    if kind.checkpoints is None:
        raise ValueError(f"the {kind.name} agent does not train as a population")
    demos = load_demonstrations(first.demos) if first.demos else None
    started = int(time.time() * 1000)  # the members train together: the program's time
    outputs: dict[int, TrainOutput] = {}
    for env, indices in _by_environment(task.members):
        trainer = PopulationTrainer(
            [_member(task.members[i]) for i in indices],
            env,
            first.episodes,
            demos,
            bounds=task.bounds,
            layout=task.layout,
            device=task.device,
        )
        trainer.run()
        for i, result in zip(indices, trainer.results(), strict=True):
            on_host = dataclasses.replace(result, params=[p.detach().cpu() for p in result.params])
            outputs[i] = kind.checkpoints.output(_Trained(on_host))
    return [
        record_seeds(member, kind, stored_env(member.env, member.scheme), outputs[i], started, t0)
        for i, member in enumerate(task.members)
    ]


def _member(task: SeedTask) -> Member:
    return Member(kind_of(task.preset).config_from_dict(task.agent), tuple(task.seeds))


def _by_environment(members: list[SeedTask]) -> list[tuple[EnvConfig, list[int]]]:
    """The members' indices grouped by environment, in order of first appearance."""
    groups: dict[str, list[int]] = {}
    for i, member in enumerate(members):
        groups.setdefault(json.dumps(member.env, sort_keys=True), []).append(i)
    first = [members[g[0]] for g in groups.values()]
    return [(stored_env(m.env, m.scheme), g) for m, g in zip(first, groups.values(), strict=True)]


def population_bounds(spec: StudySpec) -> PopulationBounds:
    """The widest configuration a trial of ``spec`` can have, from the spec alone: the
    maxima over every grid point, or over the configurations at each end of each range
    (which see what the spec adds: ``batch_total``, a ``preset`` parameter) widened to the
    search space's upper bounds. A grouped layout pads no layers (``hidden = ()``).

    Raises:
        ValueError: the trials' depths differ, which a padded program cannot hold.
    """
    if spec.kind == "grid":
        names = list(spec.grid)
        points: Iterable[dict[str, Any]] = (
            dict(zip(names, values, strict=True))
            for values in itertools.product(*spec.grid.values())
        )
    else:
        points = (params for _, _, params in extreme_points(spec.search_space_in_effect()))
    shapes = [_shape(spec.configs(params)[0]) for params in points]
    if spec.kind == "tpe":
        space, base = spec.search_space_in_effect(), spec.configs({})[0]
        shapes.append(_shape(PopulationBounds.from_search_space(space, base)))
    sizes = {key: max(shape[key] for shape in shapes) for key in _SIZES}
    if spec.parallel.population_layout == "grouped":
        return PopulationBounds(hidden=(), **sizes)
    depths = sorted({len(shape["hidden"]) for shape in shapes})
    if len(depths) > 1:
        raise ValueError(
            f"'padded' with trials of {' and '.join(map(str, depths))} hidden layers (zero "
            "padding cannot add layers); allowed: 'grouped'"
        )
    widths = zip(*(shape["hidden"] for shape in shapes), strict=True)
    return PopulationBounds(tuple(max(w) for w in widths), **sizes)


_SIZES = ("batch_size", "k_demo", "replay_capacity")


def _shape(of: Any) -> dict[str, Any]:
    """What a configuration (or bounds) says about the shapes of a program."""
    return {"hidden": tuple(of.hidden), **{key: int(getattr(of, key)) for key in _SIZES}}


__all__ = ["PopulationTask", "population_bounds", "train_population"]
