"""The ``[pbt]`` table of a population-based-training spec, and what such a spec may ask.

A ``kind = "pbt"`` spec trains a population of members, each K seeds of our batched DQN,
that Ray Tune's PBT or PB2 scheduler perturbs every ``interval_episodes`` episodes (issue
#18). The hyperparameters to perturb are the spec's ``[search_space]``, in the same form
as a TPE study's; only the ones a running trainer can take mid-run are allowed
(:data:`PERTURBABLE`): a layer size, the replay capacity or an environment field would
need a new network, memory or world, so they are refused in one line.

This module imports nothing of the spec module (which imports it): :func:`check_pbt`
returns the one-line problem of a parsed spec and the spec module raises it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, ConfigDict, field_validator

if TYPE_CHECKING:
    from agents.registry import AgentKind
    from studies.spec import StudySpec

SCHEDULERS = ("pbt", "pb2")
#: DQN hyperparameters a trainer can take between two steps, and why each is live: the
#: trainer reads them from its config every step (epsilon, gamma, minibatch sizes, target
#: copies) or from its optimiser's parameter groups (learning rate, RMSprop constants).
PERTURBABLE: dict[str, str] = {
    "lr": "optimiser",
    "rms_alpha": "optimiser",
    "rms_eps": "optimiser",
    "gamma": "config",
    "eps_start": "config",
    "eps_final": "config",
    "eps_decay_episodes": "config",
    "target_sync_steps": "config",
    "batch_size": "config",
    "k_demo": "config",
}


class PBTSpec(BaseModel):
    """``[pbt]``: the population and how its scheduler perturbs it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    scheduler: str = "pbt"
    """``pbt`` (Jaderberg et al. 2017: clone a top member, perturb by the factors or
    resample) or ``pb2`` (Parker-Holder et al. 2020: a GP bandit picks the new values;
    continuous ranges only; needs scikit-learn)."""
    population: int = 4
    """Members trained side by side (each one Tune trial of K seeds)."""
    interval_episodes: int
    """Episodes (of every seed of a member) between two perturbations."""
    quantile: float = 0.25
    """The bottom fraction of members clones the top fraction, in (0, 0.5]."""
    resample_probability: float = 0.25
    """PBT: the chance that a perturbed value is drawn afresh from its range instead."""
    perturbation_factors: tuple[float, float] = (1.2, 0.8)
    """PBT: a continuous value is multiplied by one of these (then kept in its range)."""

    @field_validator("scheduler")
    @classmethod
    def _known_scheduler(cls, value: str) -> str:
        if value not in SCHEDULERS:
            raise ValueError(f"{value!r} is unknown; allowed: {', '.join(map(repr, SCHEDULERS))}")
        return value

    @field_validator("population")
    @classmethod
    def _population(cls, value: int) -> int:
        if value < 2:
            raise ValueError(f"{value!r}; allowed: an integer >= 2 (members clone each other)")
        return value

    @field_validator("interval_episodes")
    @classmethod
    def _interval(cls, value: int) -> int:
        if value < 1:
            raise ValueError(f"{value!r}; allowed: an integer >= 1")
        return value

    @field_validator("quantile")
    @classmethod
    def _quantile(cls, value: float) -> float:
        if not (math.isfinite(value) and 0.0 < value <= 0.5):
            raise ValueError(f"{value!r} is outside (0, 0.5]; allowed: a fraction in (0, 0.5]")
        return value

    @field_validator("resample_probability")
    @classmethod
    def _probability(cls, value: float) -> float:
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"{value!r}; allowed: a probability in [0, 1]")
        return value

    @field_validator("perturbation_factors", mode="before")
    @classmethod
    def _two_factors(cls, value: Any) -> Any:
        if not isinstance(value, list | tuple) or len(value) != 2:
            raise ValueError(f"{value!r}; allowed: two numbers > 0, e.g. [1.2, 0.8]")
        return value

    @field_validator("perturbation_factors")
    @classmethod
    def _factors(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not all(math.isfinite(f) and f > 0 for f in value):
            raise ValueError(f"{list(value)!r}; allowed: two numbers > 0, e.g. [1.2, 0.8]")
        return value

    def milestones(self, episodes: int) -> list[int]:
        """The episode counts at which a member reports: every interval, and the end."""
        out = list(range(self.interval_episodes, episodes, self.interval_episodes))
        return [*out, episodes]


def _perturbable(kind: AgentKind) -> bool:
    """Whether a kind's trainer can be checkpointed and take new values mid-run (DQN)."""
    return kind.checkpoints is not None and "lr" in kind.config_type.model_fields


def check_pbt(spec: StudySpec, kind: AgentKind) -> str | None:
    """The first problem of a parsed spec's PBT settings as ``field: message`` (one line),
    or None. Checks a non-pbt spec only for a stray ``[pbt]`` table."""
    p = spec.pbt
    if spec.kind != "pbt":
        if p is not None:
            return f"pbt: a [pbt] table is only for kind = 'pbt' (kind is {spec.kind!r})"
        return None
    if p is None:
        return "pbt: a 'pbt' study needs a [pbt] table (population, interval_episodes, ...)"
    if not _perturbable(kind):
        from agents.registry import all_presets, kind_of

        dqn = sorted(p for p in all_presets() if _perturbable(kind_of(p)))
        return (
            f"agent.preset: {spec.agent.preset!r} is a {kind.name} preset; a 'pbt' study "
            f"perturbs a DQN trainer mid-run; allowed: {dqn}"
        )
    if p.scheduler == "pb2":
        for name in ("resample_probability", "perturbation_factors"):
            if name in p.model_fields_set:
                return (
                    f"pbt.{name}: only for scheduler = 'pbt' (pb2's GP bandit chooses the "
                    "new values); allowed: leave it out with pb2"
                )
    for field, value, why in (
        ("n_trials", spec.n_trials, "its size is [pbt] population"),
        ("grid", spec.grid or None, "it perturbs [search_space]"),
        ("search_space_fn", spec.search_space_fn, "name the perturbed ones in [search_space]"),
    ):
        if value is not None:
            return f"{field}: {value!r} is not used by a 'pbt' study ({why}); allowed: leave it out"
    if spec.pruner.active:
        return (
            f"pruner.type: {spec.pruner.type!r}; a 'pbt' study is scheduled by [pbt] "
            "scheduler; allowed: 'none'"
        )
    if spec.parallel.seed_waves != 1:
        return (
            f"parallel.seed_waves: {spec.parallel.seed_waves}; a member trains its seeds "
            "as one batch; allowed: 1"
        )
    if not spec.search_space:
        return "search_space: a 'pbt' study needs the hyperparameters to perturb in [search_space]"
    for name, entry in spec.search_space.items():
        problem = _check_entry(name, entry, p.scheduler, kind)
        if problem is None and entry.target(name) == "k_demo" and spec.demos is None:
            # a member whose trainer cannot start would stop the whole population
            problem = "k_demo needs a demonstration file; allowed: set demos = FILE"
        if problem is not None:
            return f"search_space.{name}: {problem}"
    low = 2 if spec.loss == "area" else 1  # the area under a curve needs 2 episodes
    if not low <= p.interval_episodes < spec.episodes:
        return (
            f"pbt.interval_episodes: {p.interval_episodes} with episodes = {spec.episodes}"
            f"{' and loss = area' if low == 2 else ''}; allowed: {low} to {spec.episodes - 1}"
        )
    return None


def _check_entry(name: str, entry: Any, scheduler: str, kind: AgentKind) -> str | None:
    target = entry.target(name)
    if target not in PERTURBABLE:
        if target.startswith("hidden") or target == kind.layers:
            why = "a layer size cannot change while a member trains"
        elif target.startswith("env."):
            why = "the environment cannot change while a member trains"
        elif target == "replay_capacity":
            why = "the replay memory's size cannot change while a member trains"
        else:
            why = f"{target!r} is not a hyperparameter a running trainer can take"
        return f"{why}; allowed (perturbable): {sorted(PERTURBABLE)}"
    if scheduler == "pb2" and entry.type == "categorical":
        return "scheduler = 'pb2' perturbs continuous ranges only; allowed: int or float"
    if entry.at_most is not None:
        return f"at_most = {entry.at_most!r} is not supported by a 'pbt' study; allowed: leave it"
    return None


__all__ = ["PERTURBABLE", "SCHEDULERS", "PBTSpec", "check_pbt"]
