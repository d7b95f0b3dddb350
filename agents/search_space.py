"""Search spaces as data: one :class:`ParamSpec` per parameter, asked in declaration order.

The form is that of a study spec's ``[search_space]`` table (TOML), and every agent kind
declares its default space in it (``agents.registry``). rl-baselines3-zoo's lesson is kept
as data instead of code: a parameter may be searched on another scale than the one the
agent reads (``transform``), stand for a labelled value (``values``), be capped by
another parameter (``at_most``), and have its true value recorded as a trial user
attribute (``record``). :func:`suggest` asks an Optuna trial for every parameter exactly
as a define-by-run function would (same names, distributions and order).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, model_validator

#: Fields added to the TOML form after studies were stored: left out of a parameter's
#: fingerprint while unset, so stored studies keep comparing equal.
_LATER_FIELDS = ("param", "transform", "values", "at_most", "record")


class ParamSpec(BaseModel):
    """One dimension of a search space (a ``[search_space]`` entry of a study spec)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    type: Literal["int", "float", "categorical"]
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: list[Any] | None = None
    param: str | None = None
    """The agent parameter the value sets (default: the entry's own name)."""
    transform: Literal["one_minus"] | None = None
    """``one_minus``: the agent reads 1 - value (e.g. gamma searched as 1 - gamma, log)."""
    values: dict[str, Any] | None = None
    """Categorical: the value each choice (a label) stands for; lists become tuples."""
    at_most: str | None = None
    """Capped by the value of this other parameter (e.g. batch_size at most n_steps)."""
    record: bool = False
    """Record the value the agent reads as a trial user attribute (under ``param``)."""

    @model_validator(mode="after")
    def _check(self) -> ParamSpec:
        if self.type == "categorical":
            if not self.choices:
                raise ValueError("categorical parameters need a non-empty 'choices' list")
            if self.values is not None and not all(
                isinstance(c, str) and c in self.values for c in self.choices
            ):
                raise ValueError(f"'values' needs an entry for every choice of {self.choices}")
            if self.transform is not None:
                raise ValueError("'transform' applies to float parameters only")
            return self
        if self.values is not None:
            raise ValueError("'values' applies to categorical parameters only")
        if self.transform is not None and self.type != "float":
            raise ValueError("'transform' applies to float parameters only")
        if self.low is None or self.high is None:
            raise ValueError(f"{self.type} parameters need 'low' and 'high'")
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise ValueError("'low' and 'high' must be finite")
        if self.low > self.high:
            raise ValueError(f"low = {self.low} is greater than high = {self.high}")
        if self.log and self.low <= 0:
            raise ValueError(f"log-scaled parameters need low > 0, got low = {self.low}")
        return self

    def target(self, name: str) -> str:
        """The agent parameter that the entry ``name`` sets."""
        return self.param or name

    def agent_value(self, suggested: Any) -> Any:
        """What the agent reads for a suggested value."""
        if self.transform == "one_minus":
            return 1 - suggested
        if self.values is not None:
            value = self.values[suggested]
            return tuple(value) if isinstance(value, list) else value
        return suggested

    def example(self) -> Any:
        """A valid suggestion: the first choice or the low end (to check a spec early)."""
        if self.type == "categorical":
            assert self.choices is not None
            return self.choices[0]
        assert self.low is not None
        return int(self.low) if self.type == "int" else float(self.low)

    def extremes(self) -> list[Any]:
        """Every suggestion a spec must be checked at: each choice, or both ends of the
        range (the highest value the step reaches, as Optuna does)."""
        if self.type == "categorical":
            assert self.choices is not None
            return list(self.choices)
        assert self.low is not None and self.high is not None
        high = self.high
        if self.step:
            high = self.low + math.floor((self.high - self.low) / self.step + 1e-9) * self.step
        if self.type == "int":
            return [int(self.low), int(high)]
        return [float(self.low), float(high)]

    def fingerprint(self) -> dict[str, Any]:
        """The stored form: what a study compares on resume (unset later fields left out)."""
        data = self.model_dump()
        for name in _LATER_FIELDS:
            if data[name] == ParamSpec.model_fields[name].default:
                del data[name]
        return data


def check_space(space: Mapping[str, ParamSpec]) -> None:
    """A ``ValueError`` naming the entry whose ``at_most`` names no parameter of ``space``."""
    targets = {p.target(n) for n, p in space.items()}
    for name, p in space.items():
        if p.at_most is not None and p.at_most not in targets:
            raise ValueError(
                f"{name}: at_most = {p.at_most!r} is not a parameter; allowed: {sorted(targets)}"
            )


def suggest(trial: Any, space: Mapping[str, ParamSpec]) -> dict[str, Any]:
    """Ask ``trial`` (an Optuna trial) for every parameter of ``space``, in order.

    Returns:
        The agent's parameters by name (see :class:`ParamSpec` for the reparametrisations).
    """
    params: dict[str, Any] = {}
    for name, p in space.items():
        value = p.agent_value(_ask(trial, name, p))
        if p.record:
            trial.set_user_attr(p.target(name), value)
        params[p.target(name)] = value
    return _capped(space, params)


def example(space: Mapping[str, ParamSpec]) -> dict[str, Any]:
    """The parameters :func:`suggest` returns when every suggestion is its example."""
    return _capped(space, {p.target(n): p.agent_value(p.example()) for n, p in space.items()})


def extreme_points(space: Mapping[str, ParamSpec]) -> Iterator[tuple[str, Any, dict[str, Any]]]:
    """``(entry, suggestion, parameters)`` for every extreme of every entry, the other
    entries at their examples: what a spec is checked at before anything runs."""
    base = {p.target(n): p.agent_value(p.example()) for n, p in space.items()}
    for name, p in space.items():
        for value in p.extremes():
            yield name, value, _capped(space, {**base, p.target(name): p.agent_value(value)})


def _ask(trial: Any, name: str, p: ParamSpec) -> Any:
    if p.type == "categorical":
        return trial.suggest_categorical(name, p.choices)
    assert p.low is not None and p.high is not None
    if p.type == "int":
        return trial.suggest_int(name, int(p.low), int(p.high), step=int(p.step or 1), log=p.log)
    return trial.suggest_float(name, p.low, p.high, step=p.step, log=p.log)


def _capped(space: Mapping[str, ParamSpec], params: dict[str, Any]) -> dict[str, Any]:
    for name, p in space.items():
        if p.at_most is not None:
            target = p.target(name)
            params[target] = min(params[target], params[p.at_most])
    return params


__all__ = ["ParamSpec", "check_space", "example", "extreme_points", "suggest"]
