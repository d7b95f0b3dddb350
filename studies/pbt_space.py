"""A spec's ``[search_space]`` as Ray Tune sees it in a population study, and back.

Tune's config of a member holds one *coordinate* per search-space entry, under the
entry's name. For PBT the coordinate is the value itself: a continuous value is perturbed
multiplicatively (by ``perturbation_factors``), which moves a log-scaled one evenly on
its scale; a categorical one moves to a neighbouring choice. PB2's Gaussian-process
bandit works on plain ``[low, high]`` bounds, so a log-scaled entry's coordinate is its
``log10`` there. :meth:`TuneSpace.decode` turns a config into the agent's parameters,
kept in range and on the entry's step (Tune's perturbations know neither), through the
entry's reparametrisation (``transform``, ``values``), exactly as a TPE trial's are.

A member's first values are drawn here, not by Tune, from the study seed and the member
(:func:`initial_configs`), so that a population starts the same on every machine.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.search_space import ParamSpec
from lander.vocabulary import derive_rng


@dataclass(frozen=True)
class TuneSpace:
    """The perturbed entries of a spec and the scheduler that perturbs them."""

    entries: tuple[tuple[str, ParamSpec], ...]
    scheduler: str
    """``pbt`` or ``pb2`` (see the module docstring)."""

    @classmethod
    def of(cls, space: Mapping[str, ParamSpec], scheduler: str) -> TuneSpace:
        return cls(tuple(space.items()), scheduler)

    def _log_coordinate(self, p: ParamSpec) -> bool:
        return self.scheduler == "pb2" and p.log and p.type != "categorical"

    def mutations(self) -> dict[str, Any]:
        """What the scheduler perturbs: Tune domains and choice lists (PBT's
        ``hyperparam_mutations``) or ``[low, high]`` bounds (PB2's ``hyperparam_bounds``)."""
        from ray import tune

        out: dict[str, Any] = {}
        for name, p in self.entries:
            if p.type == "categorical":
                out[name] = list(p.choices or [])
                continue
            assert p.low is not None and p.high is not None
            if self.scheduler == "pb2":
                low, high = (math.log10(p.low), math.log10(p.high)) if p.log else (p.low, p.high)
                out[name] = [float(low), float(high)]
            elif p.type == "int":
                low, high = int(p.low), int(p.high)
                out[name] = tune.lograndint(low, high + 1) if p.log else tune.randint(low, high + 1)
            else:
                out[name] = tune.loguniform(p.low, p.high) if p.log else tune.uniform(p.low, p.high)
        return out

    def coordinate(self, name: str, value: Any) -> Any:
        """The coordinate of a suggested ``value`` of entry ``name``."""
        p = dict(self.entries)[name]
        return math.log10(value) if self._log_coordinate(p) else value

    def suggested(self, config: Mapping[str, Any]) -> dict[str, Any]:
        """Each entry's suggested value (as a TPE trial would suggest it), in range."""
        out: dict[str, Any] = {}
        for name, p in self.entries:
            c = config[name]
            if p.type == "categorical":
                choices = list(p.choices or [])
                out[name] = c if c in choices else choices[0]
                continue
            value = 10.0 ** float(c) if self._log_coordinate(p) else float(c)
            out[name] = _on_grid(value, p)
        return out

    def decode(self, config: Mapping[str, Any]) -> dict[str, Any]:
        """The agent's parameters (by the names they set) of a member's Tune config."""
        values = self.suggested(config)
        return {p.target(n): p.agent_value(values[n]) for n, p in self.entries}

    def clip(self, config: dict[str, Any]) -> dict[str, Any]:
        """Tune's explore hook: a perturbed config, every coordinate back in range and on
        its step (PBT multiplies without looking at the range)."""
        values = self.suggested(config)
        return {**config, **{n: self.coordinate(n, values[n]) for n, _ in self.entries}}


def _on_grid(value: float, p: ParamSpec) -> Any:
    """``value`` clipped to ``[low, high]``, on the entry's step, as its type."""
    assert p.low is not None and p.high is not None
    value = min(max(value, p.low), p.high)
    if p.step:
        value = p.low + round((value - p.low) / p.step) * p.step
        value = min(value, p.high)
    if p.type == "int":
        return round(value)
    return float(value)


def initial_configs(space: TuneSpace, population: int, study_seed: int) -> list[dict[str, Any]]:
    """Each member's first Tune config: a uniform draw (log-uniform on a log scale) per
    entry, from member ``m``'s own stream (the fork stream's generation 0)."""
    configs = []
    for member in range(population):
        rng = derive_rng("member-fork", member, 0, study_seed % 2**32)
        config = {name: space.coordinate(name, _draw(rng, p)) for name, p in space.entries}
        configs.append(config)
    return configs


def _draw(rng: np.random.Generator, p: ParamSpec) -> Any:
    if p.type == "categorical":
        choices = list(p.choices or [])
        return choices[int(rng.integers(len(choices)))]
    assert p.low is not None and p.high is not None
    if p.log:
        value = math.exp(rng.uniform(math.log(p.low), math.log(p.high)))
    elif p.type == "int":
        value = float(rng.integers(int(p.low), int(p.high) + 1))
    else:
        value = float(rng.uniform(p.low, p.high))
    return _on_grid(value, p)


__all__ = ["TuneSpace", "initial_configs"]
